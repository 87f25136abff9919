# SelfD's planner (Fig. 8a): one learned BEV projection per command branch.
kind: bev_multi
backbone: ${profile.backbone}
image_size: ${profile.image_size}   # must equal the prepared stores' frames
use_speed: true
use_command: true
hidden: 256
dropout: 0.25
speed_scale: 10.0                   # the speed input is speed / speed_scale (m/s)
pretrained: null                    # path to an ImageNet resnet state_dict (never downloaded)
