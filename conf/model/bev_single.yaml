# Fig. 8b: one learned BEV projection shared by every command branch.
defaults:
  - bev_multi
  - _self_
kind: bev_single
