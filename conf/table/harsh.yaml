# Table 3: the condition subsets (night, rain) of each target, for the baseline and SelfD
# (what-if uniform) pre-trained and fine-tuned. The same stages as Table 2's rows: a sweep of
# both computes them once. (The file format is described in architecture.yaml.)
name: harsh
title: Generalization to Harsh Conditions
cell: selfd
seeded: true
# targets: data.harsh_targets, the three targets and (embedded world) their relit day / night twins
overrides: [source=nuscenes_boston, 'targets=${data.harsh_targets}', labeler=whatif_uniform]
rows:
  blind: [table.cell=blind]                  # control: the strongest blind (speed + command, no image), chosen by CV on train
  blind_linear: [table.cell=blind_linear]  # control: the per-command linear fit on speed (a weaker blind)
  bev_planner: [table.cell=supervised]
  grey_bev_planner: [table.cell=supervised, eval_image=grey]  # control: the same weights, every image mid-grey
  pretrained: [selfd.evaluate=pretrained]
  finetuned: [selfd.evaluate=finetuned]
  grey_finetuned: [selfd.evaluate=finetuned, eval_image=grey]  # control, as grey_bev_planner
  # ceilings (Table 2's trainings): the planner trained on each target's own train split (a relit
  # twin: its target's), and SelfD fine-tuned on the web clips' true labels
  oracle_target: [table.cell=oracle_target]
  truth_web: [selfd.evaluate=finetuned, labeler=truth]
columns:
  - {target: nuscenes_singapore, subset: night}
  - {target: argoverse, subset: rain}
  - {target: argoverse, subset: night}
  - {target: waymo, subset: rain}
  - {target: waymo, subset: night}
  # the night gate's twins (embedded world): every val scene relit at day, then at night
  - {target: nuscenes_singapore_day, subset: all, metrics: [ade]}
  - {target: nuscenes_singapore_night, subset: all, metrics: [ade]}
  - {target: waymo_day, subset: all, metrics: [ade]}
  - {target: waymo_night, subset: all, metrics: [ade]}
metrics: [ade, fde]
report:
  label: Table 3
  order: 3
  paper: harsh
  note: >-
    The relit columns (embedded world only) are the night gate's measurement: every val scene of
    nS-Singapore and Waymo rendered once at day and once at night, the same drives, weather and rig,
    so their difference is the light's alone (a target's own night and day subsets are different scenes).
    The grey rows are the same weights shown every image as mid-grey: night can take away at most
    what the image gives, the gap between a row and its grey row on the relit day.
