# Figure 7: error vs hours of pseudo-labelled web video (fine-tuned SelfD, what-if uniform).
# The hours are the profile's `hours` list (three values), then this table's two more for that
# profile (`more_hours`: laptop 30 and 100 h, the paper's 10 .. 100 h range at the laptop's scale;
# here, not in the profile, so that no other table's cell keys change). Each run is tagged with its
# hours, which make the report's rows and the PNG curve's x axis. (Format: architecture.yaml.)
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
  hours_4: ['profile.web_hours=${table.more_hours.${profile.name}.0}']
  hours_5: ['profile.web_hours=${table.more_hours.${profile.name}.1}']
more_hours:                  # per profile name; a profile of your own adds its entry here
  smoke: [2.0, 2.5]
  laptop: [30.0, 100.0]
  paper: [1.0, 3.0]          # its `hours` are 10, 30, 100: together the laptop's five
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
