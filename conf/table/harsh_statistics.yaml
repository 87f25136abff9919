# Table 7: driving scenes per condition in each target dataset, counted from the prepared
# stores themselves (train and val splits). Metrics: <dataset>/all/<condition>_scenes.
# (The file format is described in architecture.yaml.)
name: harsh_statistics
title: Harsh Conditions Data Statistics
cell: statistics
seeded: false
splits: [train, val]
conditions: {night: time_of_day==night, rainy: weather==rain}
overrides: []
rows:
  nuscenes_singapore: [source=nuscenes_singapore]
  argoverse: [source=argoverse]
  waymo: [source=waymo]
columns:
  - {target: source, subset: all}
metrics: [total_scenes, night_scenes, rainy_scenes]
report:
  label: Table 7
  order: 7
  paper: harsh_statistics
  row_field: target          # a run's dataset is its row
  counts: true
