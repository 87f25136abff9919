# Table 7: driving scenes per condition in each target dataset, counted from the prepared
# stores themselves (train and val splits). Metrics: <dataset>/all/<condition>_scenes,
# <split>_frames and, for the web clips, the rig's spread (selfd/stages/statistics.py). Beside
# the paper's rows: the web set (clips; its only split is train) and the labelled source.
# (The file format is described in architecture.yaml.)
name: harsh_statistics
title: Harsh Conditions Data Statistics
cell: statistics
seeded: false
splits: [train, val]
conditions: {night: time_of_day==night, rainy: weather==rain, dusk: time_of_day==dusk,
             left_hand: handedness==left}
overrides: []
rows:
  nuscenes_singapore: [source=nuscenes_singapore]
  argoverse: [source=argoverse]
  waymo: [source=waymo]
  web: [source=web, 'table.splits=[train]']
  nuscenes_boston: [source=nuscenes_boston]
columns:
  - {target: source, subset: all}
metrics: [total_scenes, night_scenes, rainy_scenes, dusk_scenes, left_hand_scenes, train_frames,
          fov_min, fov_max, mount_min, mount_max]
report:
  label: Table 7
  order: 7
  paper: harsh_statistics
  row_field: target          # a run's dataset is its row
  counts: true
  note: >-
    The web row counts clips, each its own town, conditions and rig, read from the truth files the
    embedded world writes beside each video (web video itself carries no conditions); left-hand
    traffic and the rig's spread are recorded for web clips only. nS-Boston, the labelled source
    and no target, is there for its train frames: the web set's against the source's.
