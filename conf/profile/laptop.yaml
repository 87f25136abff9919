# laptop: the default profile - a 2-core CPU, no GPU; sized by the learning curve
# (python -m benchmarks.learning_curve -> reports/learning_curve.png, docs/ARCHITECTURE.md "Profiles").
#
# The model: bev_multi on a ResNet-18 of base width 16 (resnet18_w16, 1/16 of its FLOPs) at 96x54.
# At 10.4K samples seen it scores nS-Boston val ADE 0.78 (blind 1.11, ratio 0.70) where resnet18 at
# 128x72 needed 2x the samples for 0.70 and trains ~6x slower (~27 vs ~170 samples/s, 2 threads).
# The image gate (ADE <= 0.8 x blind) needs ~10K samples seen: 0.1 x 8 epochs passes (0.70, cosine
# lr 0.68), 0.1 x 4 does not (0.89), 0.05 x 16 barely misses (0.83) - more frames beat more epochs.
# So: 1,300 nS-Boston training frames (scale 0.1 of 13K) x 8 epochs, cosine lr decay (a departure:
# the paper states no schedule), ~90 s per source training. With the rig jitter below the same
# point scores 0.77 (ratio 0.69; x4 epochs 1.00, x16 0.68, 0.2 x 4 0.83): the jitter costs the
# source nothing at 8 epochs.
# Web video: short clips of 20-30 s (each its own town, traffic side, day/dusk/night 50/20/30 %,
# clear/cloudy/rain 40/35/25 % and camera rig: HFOV 45-100 deg, height 1.1-2.6 m, pitch -3..10 deg,
# +-0.6 m lateral), one nominal hour = 340 s of driving: 10 h ~ 136 clips, ~6,800 frames at 2 fps =
# 5.2x the 1,300 source frames (the paper: 10 h ~ 5.5x nS-Boston). A larger `hours` adds clips to a
# smaller one's (a superset). Pre-training runs the same 8 epochs on it (~55K samples, ~6 min): a
# 5x larger set gets 5x the steps, as in the paper.
# Eval splits: every val split is 480 frames = 60 scenes of 8 frames (every 5th key frame) in 8
# towns the training never sees; conditions are stratified, so nS-Singapore val has 15 night
# scenes, Waymo 11 night / 4 rain, nS-Boston 12 rain, Argoverse 3 night / 1 rain.
# All of this is far below the paper's setting (profile=paper); every report says so.
name: laptop
image_size: [96, 54]         # W x H of stored frames and of the planner input
backbone: resnet18_w16
scale: 0.1                   # share of the paper's split sizes (Sec. 4.1) for the train splits
samples: {val: 480}          # exact frames per split where given (val: 60 scenes x 8); else from scale
epochs: 8
batch_size: 32
lr: 1.0e-3
lr_schedule: cosine          # or constant (conf/train/default.yaml); the paper states none
checkpoint_every_steps: null  # last.pt after every epoch: a checkpoint is ~26 MB
amp: false
# Rig jitter (ours, a departure: the paper trains without it, from ImageNet features that already
# see across rigs): every training image zoomed by exp(U[-0.34, 0.34]) (focal length 0.71-1.40x)
# and shifted vertically by up to 10 % of half its height. Without it the baseline's Waymo score owes
# nothing to the image (grey images score the same), so night cannot be harder there
# (reports/experiments/rig_augmentation). Models with a known camera train without it.
rig_jitter: {zoom: 0.34, shift: 0.1}
web_hours: 10.0              # nominal hours of web video (Table 2's 10 h) ...
web_seconds_per_hour: 340.0  # ... each rendered as 340 s of driving (10 h: ~136 clips, ~6,800 frames)
hours: [1.0, 3.0, 10.0]      # Fig. 7's x axis, 10x like the paper's 10 .. 100 h; 10 h is Table 2's
                             # (shared); 1 h and 3 h add 14 + 41 clips' pre-training
# Table 5 (closed_loop: 4 rows = 6 trainings, the union's pre-training twice as long, 2 labellings,
# 4 x routes x weathers episodes): 1,600 Town 1 frames x 12 epochs is ~35-75 s per training on 2
# cores (closed_loop_curve); the first 50 Town 2 routes in the train weather and the unseen one are
# 100 episodes a row, driven in lockstep batches (~2 s an episode). Issue 30 sized them from the
# variance of the committed 3 seeds x 25 routes (Table 5's power section): the rows' paired SR
# differences vary little between routes and seeds beside an episode's own chance (sigma ~35
# points), so resolution grows with seeds x routes; at 8 seeds x 50 routes the model predicts ~6
# points over both weathers and ~8 per weather (<= 6 per weather needs ~10 seeds x 100 routes,
# ~4.5 h of 2 cores). The first 25 routes are the ones of the 25-route table (make_routes). The timeout
# (NoCrash: length / 2 m/s + 30 s, up to ~1950 steps, ~50 s) is cut to length / 4 m/s + 10 s (up
# to ~920 steps, ~24 s; the expert averages 6.8 m/s), and standing for 20 s ends an episode.
closed_loop:
  # sized from benchmarks/closed_loop_curve (reports/closed_loop_curve.json, 10 Town 2 routes,
  # day_clear): 800 x 12 -> 50 % SR, 1,600 x 8 -> 30 %, 1,600 x 12 -> 50 % (steps of 10 points)
  samples: {train: 1600, unlabelled: 1600, val: 400}
  epochs: 12
  recovery: 1.0              # share of train / unlabelled scenes with expert noise injection (CIL)
  labels: centre             # recovery labels: the route's centre line (issue 13: the driven plan reaches 60 % SR)
  points_loss: 20.0          # image-plane L1 of the planner's points, x 20 (issue 13: without it 0 % SR)
  routes: 50
  weathers: [day_clear, dusk_rain]
  record: 1
  episode: {timeout_speed: 4.0, timeout_slack: 10.0, max_stopped_s: 20.0}
