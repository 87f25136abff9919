"""The ground floor: vocabulary every other package shares and none owns (docs/ARCHITECTURE.md,
Layers). It imports nothing of selfd but selfd.errors.

- schema.py: the sample, commands, waypoint horizon, condition names (once selfd/data/schema.py,
  which re-exports it under the old path).
"""
