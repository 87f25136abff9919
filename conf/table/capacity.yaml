# Capacity (beyond the paper, issue 28): the Fig. 7 recipe (fine-tuned SelfD, what-if uniform,
# nS-Boston source) at the profile's three hours of web video, with the profile's planner
# (resnet18_w16 at the laptop profile) and a wider one (resnet18_w32: twice its base width, ~2.2x
# the FLOPs): the paper leaves "larger network capacity" to future study (Sec. 4.5, beside Fig. 7).
# The wider backbone is `wider` per profile name; the width is the whole recipe's (teacher,
# student pre-training and fine-tuning), as a user would set profile.backbone. The narrow rows are Fig. 7's hours_low/mid/high trainings (the same stage
# keys: cached). Each run is tagged with its hours and backbone: the figure's x axis and its lines.
name: capacity
title: Error vs Hours of Web Video at Two Planner Widths
cell: selfd
seeded: true
tags: {hours: profile.web_hours, backbone: profile.backbone}
overrides: [source=nuscenes_boston, 'targets=[nuscenes_singapore,argoverse,waymo]', labeler=whatif_uniform]
rows:
  narrow_low: ['profile.web_hours=${profile.hours.0}']
  narrow_mid: ['profile.web_hours=${profile.hours.1}']
  narrow_high: ['profile.web_hours=${profile.hours.2}']
  wide_low: ['profile.web_hours=${profile.hours.0}', 'profile.backbone=${table.wider.${profile.name}}']
  wide_mid: ['profile.web_hours=${profile.hours.1}', 'profile.backbone=${table.wider.${profile.name}}']
  wide_high: ['profile.web_hours=${profile.hours.2}', 'profile.backbone=${table.wider.${profile.name}}']
wider:                       # per profile name; a profile of your own adds its entry here
  smoke: resnet18_w32
  laptop: resnet18_w32
  paper: resnet50
columns:
  - {target: nuscenes_singapore, subset: all}
  - {target: argoverse, subset: all}
  - {target: waymo, subset: all}
metrics: [ade, fde]
report:
  label: Capacity
  order: 8.5
  figure: {kind: hours_curve, file: capacity.png, link: curve, series: backbone}
