# Table 1 (+ Fig. 8b's single-branch variant): planners trained on nS-Boston, evaluated on
# nS-Singapore (ADE). Each row is a list of overrides of conf/config.yaml; every cell also logs
# FDE, collision rate and the condition subsets, and the source's own val split.
#
# A table file: name, title, cell (how a row's stages chain: selfd/sweep/build.py), seeded
# (false: one cell per row whatever `seeds` says), overrides (applied to every row, before the
# row's own and the command line's), rows, columns (what the report shows: target dataset x
# condition subset; target `source` is the row's own source dataset), metrics and report (the
# report's label, order, paper table, figure ...: selfd/report/table_conf.py; the sweep carries
# it under `table`, never in a cell's key). A new table is one such file (+ its claims, if any:
# selfd/report/claims.py).
name: architecture
title: Model Architecture
cell: supervised
seeded: true
overrides: [source=nuscenes_boston, 'targets=[nuscenes_singapore,nuscenes_boston]']
rows:                        # the bev_* rows use the default model, bev_multi (SelfD's planner)
  blind: [table.cell=blind]                  # control: the strongest blind (speed + command, no image), chosen by CV on train
  blind_linear: [table.cell=blind_linear]  # control: the per-command linear fit on speed (a weaker blind)
  cil_baseline: [model=cil]
  bev_none: [model.use_command=false, model.use_speed=false]
  bev_command: [model.use_command=true, model.use_speed=false]
  bev_speed: [model.use_command=false, model.use_speed=true]
  bev_command_speed: [model.use_command=true, model.use_speed=true]
  bev_single_branch: [model=bev_single]
columns:
  - {target: nuscenes_singapore, subset: all}
metrics: [ade]
report:                      # what the report makes of it (selfd/report/table_conf.py)
  label: Table 1
  order: 1
  paper: architecture        # its numbers in selfd/report/paper_tables.yaml
  target: nuscenes_singapore # the paper's ADE column has no dataset of its own
