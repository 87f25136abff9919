# `+table=all`: every other table in this folder, in one sweep that shares their stages.
name: all
