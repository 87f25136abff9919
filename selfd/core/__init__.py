"""The ground floor: vocabulary every other package shares and none owns (docs/ARCHITECTURE.md,
Layers). It imports nothing of selfd but selfd.errors.

- schema.py: the sample, commands, waypoint horizon, condition names (once selfd/data/schema.py,
  which re-exports it under the old path).
- camera.py: the pinhole front camera the world renders through, the CIL planner projects with
  and VO inverts.
- device.py: the torch device a process runs on, from a config's "cpu" | "cuda" | "auto".
- io.py: atomic writes (a file appears complete or not at all) and the strict JSON of metrics.
- tracks.py: ego pose tracks and the label horizon, which the real-data adapters label from
  (their poses) and VO labels from (its estimated poses).
- input_size.py: frames (a store's, a camera's, a profile's) against a planner's input size, the
  one check and error of every stage and command that feeds a planner.
"""
