# Table 5: closed-loop evaluation. Planners trained on labelled Town 1 data of the embedded
# world's nocrash_regular suite (train weathers only), driven on Town 2's routes in regular
# traffic (closed_loop.* in conf/config.yaml, sized by the profile); ADE / FDE open loop on a
# labelled Town 2 split. SelfD rows: the what-if-uniform labeler with the bev_planner row's
# model as the teacher, on unlabelled Town 1 (or Town 1 + Town 2) frames in all four weathers.
# closed_loop.recovery of the labelled and unlabelled scenes are recovery data (the expert's
# controls perturbed, labelled with its clean plan: CIL's noise injection).
# Cells of kind closed_loop (selfd/sweep/closed_loop_cells.py). (Format: architecture.yaml.)
# Columns: all episodes; the train weather day_clear and the unseen dusk_rain (every profile
# drives both); the failed episodes by cause (counts per seed; stopped = stood for
# episode.max_stopped_s).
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
  oracle_target: ['closed_loop.train_town=town2']  # ceiling: the same planner on Town 2's own labelled split
  expert: ['closed_loop.policy=expert']             # upper bound: the world's expert (no training, no ADE)
columns:
  - {target: town2, subset: all}
  - {target: town2, subset: day_clear, metrics: [sr, rc, coll_per_10km]}
  - {target: town2, subset: dusk_rain, metrics: [sr, rc, coll_per_10km]}
  - {target: town2, subset: all, metrics: [collision, off_route, timeout, stuck]}
metrics: [ade, fde, sr, rc, coll_per_10km]
report:
  label: Table 5
  order: 5
  paper: closed_loop
  target: town2
  episodes: true             # each row's recorded episodes (mp4, top-down PNG), linked
  setting_skip: []           # the setting note names the profile's closed_loop knobs too
  note: >-
    Departures from the paper's Table 5 (ours, issue 30): the laptop profile drives Town 2's first
    50 routes, where NoCrash has 25 (the routes beyond 25 are drawn as the first 25 are: random walks
    of 250-500 m that turn at an intersection at least once; the first 25 are unchanged), in the
    train weather day_clear and the unseen dusk_rain, where NoCrash drives four weathers. Rows
    oracle_target (the same planner trained on Town 2's own labelled split: the in-domain ceiling)
    and expert (the world's expert driving the same routes: the suite's upper bound) are ours.
