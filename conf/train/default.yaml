# The training recipe (selfd/train/loop.py TrainConfig, selfd/train/losses.py LossConfig).
# Adam is the only optimiser the loop has (the paper's choice). Scale knobs come from the profile.
epochs: ${profile.epochs}
batch_size: ${profile.batch_size}
lr: ${profile.lr}
# constant (the paper states no schedule) | cosine: lr x (1 + cos(pi step / steps)) / 2, decaying to
# 0 over the run's steps (pre-training's steps too). cosine is a departure from the paper.
lr_schedule: ${profile.lr_schedule}
weight_decay: 0.0
lambda_quality: 0.1          # L = L1 + lambda * BCE(quality)
quality_tau: 1.0             # metres: the quality target is 1[ADE < tau]
lambda_points: 0.0           # ours: + lambda x image-plane L1 of the bev heads' points (frames of one known camera; Table 5)
checkpoint_every_steps: ${profile.checkpoint_every_steps}  # last.pt also after every epoch
max_steps: null
grad_clip: null
deterministic: false
amp: ${profile.amp}          # bf16 autocast, CUDA only
augment:
  enabled: true
  brightness: 0.3
  contrast: 0.3
  saturation: 0.3
  gamma: 0.2
  noise_std: 4.0
  blur_prob: 0.0
  # rig jitter (ours, a departure; the profile sets it): scale ~ exp(U[-zoom, zoom]) about the centre,
  # vertical shift ~ U[-shift, shift] x half the height. Never for a known camera (CIL, lambda_points:
  # selfd/sweep/build.py train_node), whose projection the jitter would break.
  zoom: ${profile.rig_jitter.zoom}
  shift: ${profile.rig_jitter.shift}
