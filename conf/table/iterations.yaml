# Table 6: a second SelfD iteration, the fine-tuned student of the first as the next teacher.
# Iteration 1 is Table 2's what-if-uniform rows (the same stages). (Format: architecture.yaml.)
name: iterations
title: Additional Iterations
cell: selfd
seeded: true
overrides: [source=nuscenes_boston, 'targets=[nuscenes_singapore,argoverse,waymo]', labeler=whatif_uniform]
rows:
  bev_planner: [table.cell=supervised]
  iter1_pretrained: [selfd.iterations=1, selfd.evaluate=pretrained]
  iter1_finetuned: [selfd.iterations=1, selfd.evaluate=finetuned]
  iter2_pretrained: [selfd.iterations=2, selfd.evaluate=pretrained]
  iter2_finetuned: [selfd.iterations=2, selfd.evaluate=finetuned]
  oracle_target: [table.cell=oracle_target]  # ceiling: the planner trained on each target's own labelled train split (Table 2's)
  truth_web: [selfd.iterations=1, selfd.evaluate=finetuned, labeler=truth]  # ceiling: iteration 1 with the web clips' true labels (Table 2's)
columns:
  - {target: nuscenes_singapore, subset: all}
  - {target: argoverse, subset: all}
  - {target: waymo, subset: all}
metrics: [ade, fde]
report:
  label: Table 6
  order: 6
  paper: iterations
