# Tables 4 and 8: SelfD (what-if uniform) from other labelled sources. Rows are
# <source>/<variant>: the supervised baseline, the pre-trained and the fine-tuned student;
# each is evaluated on every dataset's val split (its own source's is the in-domain figure).
# (The file format is described in architecture.yaml.)
name: initial_dataset
title: Initial Dataset
cell: selfd
seeded: true
overrides: ['targets=[nuscenes_boston,nuscenes_singapore,argoverse,waymo]', labeler=whatif_uniform]
rows:
  nuscenes_singapore/bev_planner: [source=nuscenes_singapore, table.cell=supervised]
  nuscenes_singapore/pretrained: [source=nuscenes_singapore, selfd.evaluate=pretrained]
  nuscenes_singapore/finetuned: [source=nuscenes_singapore, selfd.evaluate=finetuned]
  argoverse/bev_planner: [source=argoverse, table.cell=supervised]
  argoverse/pretrained: [source=argoverse, selfd.evaluate=pretrained]
  argoverse/finetuned: [source=argoverse, selfd.evaluate=finetuned]
  waymo/bev_planner: [source=waymo, table.cell=supervised]
  waymo/pretrained: [source=waymo, selfd.evaluate=pretrained]
  waymo/finetuned: [source=waymo, selfd.evaluate=finetuned]
  oracle_target: [table.cell=oracle_target]  # ceiling: the planner trained on each target's own labelled train split (Table 2's), every source's
columns:
  - {target: nuscenes_boston, subset: all}
  - {target: nuscenes_singapore, subset: all}
  - {target: argoverse, subset: all}
  - {target: waymo, subset: all}
metrics: [ade, fde]
report:
  label: Tables 4 and 8
  order: 4
  paper: initial_dataset
