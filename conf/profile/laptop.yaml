# laptop: the default profile - a 2-core CPU, minutes per table, no GPU.
#
# How it is sized (measured on the 2-core development machine): a resnet18 bev_multi trains at
# ~60 samples/s at 128x72 with 2 threads (~40 at 160x90); the world renders ~130 samples/s.
# Table 2 is the largest table that has to fit ~20 min: ~10 trainings (teacher, 5 students
# pre-trained on pseudo-labelled web video, 4 fine-tunings) plus labelling, so ~90 s per
# training: 650 samples (scale 0.05 of nS-Boston's 13K) x 8 epochs = 5200 samples seen, ~90 s
# at 60 samples/s. Table 1 is 6 such trainings (~9 min) plus ~10 s of rendering and a few
# seconds per evaluation: within ~10 min. 128x72 rather than 160x90 buys 1.5x more training
# in the same time, which matters more here than resolution; resnet18 rather than the paper's
# resnet34 halves the step time. Web video: short clips of 20-30 s (each its own town, traffic
# side, day/dusk/night 50/20/30 %, clear/cloudy/rain 40/35/25 % and camera rig: HFOV 45-100 deg,
# height 1.1-2.6 m, pitch -3..10 deg, +-0.6 m lateral), one nominal hour = 170 s of driving: 10 h
# = 69 clips, 1,715 s, 3,455 frames at 2 fps = 5.3x the 650 source frames (the paper: 10 h ~ 5.5x
# nS-Boston). A larger `hours` adds clips to a smaller one's (a superset). Rendering the 10 h
# (10 fps mp4) takes ~2 min on 2 cores; pre-training on it for 8 epochs is 27K samples (~7.5 min).
# Eval splits: every val split is 480 frames = 60 scenes of 8 frames (every 5th key frame) in 8
# towns the training never sees; conditions are stratified, so nS-Singapore val has 15 night
# scenes, Waymo 11 night / 4 rain, nS-Boston 12 rain, Argoverse 3 night / 1 rain.
# All of this is far below the paper's setting (profile=paper); every report says so.
name: laptop
image_size: [128, 72]        # W x H of stored frames and of the planner input
backbone: resnet18
scale: 0.05                  # share of the paper's split sizes (Sec. 4.1) for the train splits
samples: {val: 480}          # exact frames per split where given (val: 60 scenes x 8); else from scale
epochs: 8
batch_size: 32
lr: 1.0e-3
lr_schedule: constant     # or cosine (conf/train/default.yaml)
checkpoint_every_steps: null  # last.pt after every epoch (~11 s): a checkpoint is ~140 MB
amp: false
web_hours: 10.0              # nominal hours of web video (Table 2's 10 h) ...
web_seconds_per_hour: 170.0  # ... each rendered as 170 s of driving (10 h: 69 clips, 3,455 frames)
hours: [1.0, 3.0, 10.0]      # Fig. 7's x axis, 10x like the paper's 10 .. 100 h; 10 h is Table 2's
                             # (shared); 1 h and 3 h add 7 + 21 clips' pre-training (~3 min)
# Table 5 (closed_loop: 4 rows = 6 trainings, the union's pre-training twice as long, 2 labellings,
# 4 x routes x weathers episodes), sized for ~15 min: 320 labelled Town 1 samples x 8 epochs is
# ~52 s per training at bench_train's 49.5 samples/s (~6 min in all). Town 2's routes are 252-330 m
# (289 mean); the expert drives one in 365-489 steps (0.1 s); with the planner in the loop a step
# costs 1/39 s (bench_closed_loop), so ~11 s per completed episode; 3 routes x 2 weathers (one
# train, the unseen one) is 24 episodes: ~4.5 min, ~10 if every one times out. The timeout
# (NoCrash: length / 2 m/s + 30 s, up to ~1950 steps, ~50 s) is cut to length / 4 m/s + 10 s (up
# to ~920 steps, ~24 s; the expert averages 6.8 m/s), and standing for 20 s ends an episode.
closed_loop:
  samples: {train: 320, unlabelled: 320, val: 80}
  routes: 3
  weathers: [day_clear, dusk_rain]
  record: 2
  episode: {timeout_speed: 4.0, timeout_slack: 10.0, max_stopped_s: 20.0}
