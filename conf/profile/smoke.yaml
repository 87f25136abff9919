# smoke: the tests' profile. Every table runs end to end in seconds on a CPU; its numbers
# mean nothing (a few samples, one epoch, tiny frames).
name: smoke
image_size: [48, 32]         # W x H of stored frames and of the planner input (>= 32 each)
backbone: resnet18_w16         # the laptop profile's narrow ResNet-18: 44 evaluations and 10 trainings of Table 2 in seconds
scale: 0.001                 # share of the paper's split sizes (unused: samples is set)
samples: {train: 16, val: 8}  # exact sample counts per split
epochs: 1
batch_size: 8
lr: 1.0e-3
lr_schedule: constant     # or cosine (conf/train/default.yaml)
checkpoint_every_steps: null  # last.pt after the (one) epoch only: checkpoints of a ResNet are 100+ MB
amp: false
rig_jitter: {zoom: 0.34, shift: 0.1}  # the laptop's, so the tests run its path
web_hours: 1.0               # nominal hours of web video ...
web_seconds_per_hour: 10.0   # ... each rendered as this many seconds of driving
web_clip_seconds: 5.0        # every web clip 5 s (1 h: 2 clips, 20 frames); other profiles: the preset's 20-30 s
hours: [0.5, 1.0, 1.5]       # Fig. 7's x axis
closed_loop:                 # Table 5: one route (252 m), one weather, cut to 50 steps (5 s) at most
  samples: {train: 16, unlabelled: 16, val: 8}   # per town
  recovery: 0.5              # share of train / unlabelled scenes with expert noise injection (CIL)
  labels: centre             # recovery labels: the route's centre line (issue 13: the driven plan reaches 60 % SR)
  points_loss: 20.0          # image-plane L1 of the planner's points, x 20 (issue 13: without it 0 % SR)
  routes: 1
  weathers: [day_clear]
  record: 1                  # the first n successes and n failures: mp4 + top-down PNG
  episode: {timeout_speed: 50.0, timeout_slack: 0.0, max_stopped_s: 1.0}  # timeout = route length / 50 m/s
