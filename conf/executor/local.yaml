# Every stage in this process, one after the other.
name: local
