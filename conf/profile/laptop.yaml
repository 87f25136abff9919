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
# resnet34 halves the step time. Web video: 10 nominal hours of 30 s each = 300 s of driving,
# 600 frames at 2 fps - about the size of the labelled set, as pre-training on it should be.
# All of this is far below the paper's setting (profile=paper); every report says so.
name: laptop
image_size: [128, 72]        # W x H of stored frames and of the planner input
backbone: resnet18
scale: 0.05                  # share of the paper's split sizes (Sec. 4.1); val = a quarter of that
samples: null                # null: sizes from scale
epochs: 8
batch_size: 32
lr: 1.0e-3
checkpoint_every_steps: null  # last.pt after every epoch (~11 s): a checkpoint is ~140 MB
amp: false
web_hours: 10.0              # nominal hours of web video (Table 2's 10 h) ...
web_seconds_per_hour: 30.0   # ... each rendered as 30 s of driving
