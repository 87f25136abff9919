# LBC's CIL baseline: image-plane points projected by the training dataset's fixed camera
# (data.datasets.<source>.camera), so it is wrong where the target's camera differs.
defaults:
  - bev_multi
  - _self_
kind: cil
