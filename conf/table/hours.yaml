# Figure 7: error vs hours of pseudo-labelled web video (fine-tuned SelfD, what-if uniform).
# The hours are the profile's `hours` list (three values); each run is tagged with its hours,
# which make the report's rows and the PNG curve's x axis. (Format: architecture.yaml.)
name: hours
title: Error vs Hours of Pseudo-Labeled Web Video
cell: selfd
seeded: true
tags: {hours: profile.web_hours}
overrides: [source=nuscenes_boston, 'targets=[nuscenes_singapore,argoverse,waymo]', labeler=whatif_uniform]
rows:
  hours_low: ['profile.web_hours=${profile.hours.0}']
  hours_mid: ['profile.web_hours=${profile.hours.1}']
  hours_high: ['profile.web_hours=${profile.hours.2}']
columns:
  - {target: nuscenes_singapore, subset: all}
  - {target: argoverse, subset: all}
  - {target: waymo, subset: all}
metrics: [ade, fde]
report:
  label: Figure 7
  order: 8
  paper: hours_scaling       # no numbers, the hours range only; the title is this file's
  row_field: hours           # the runs' hours tags are the rows (and the curve's x axis)
  figure: {kind: hours_curve, file: hours.png, link: curve}
