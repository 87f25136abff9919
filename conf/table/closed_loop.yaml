# Table 5: closed-loop evaluation. Planners trained on labelled Town 1 data of the embedded
# world's nocrash_regular suite (train weathers only), driven on Town 2's routes in regular
# traffic (closed_loop.* in conf/config.yaml, sized by the profile); ADE / FDE open loop on a
# labelled Town 2 split. SelfD rows: the what-if-uniform labeler with the bev_planner row's
# model as the teacher, on unlabelled Town 1 (or Town 1 + Town 2) frames in all four weathers.
# Cells of kind closed_loop (selfd/sweep/closed_loop_cells.py). (Format: architecture.yaml.)
name: closed_loop
title: Closed-Loop Evaluation
cell: closed_loop
seeded: true
overrides: [labeler=whatif_uniform]
rows:
  cil_baseline: [model=cil]
  bev_planner: []
  selfd_town1: ['closed_loop.unlabelled=[town1]']
  selfd_town1_2: ['closed_loop.unlabelled=[town1,town2]']
columns:
  - {target: town2, subset: all}
metrics: [ade, fde, sr, rc, coll_per_10km]
