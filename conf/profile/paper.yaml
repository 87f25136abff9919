# paper: the paper's setting (Appendix A.1, Sec. 4.1) - GPU. Full-size splits, 400x225 frames,
# ResNet-34, Adam at lr 1e-3, batch 96, 128 epochs, real-time hours of web video.
# Init is random unless model.pretrained=<ImageNet resnet34 state_dict> (the paper uses ImageNet).
name: paper
image_size: [400, 225]
backbone: resnet34
scale: 1.0
samples: null
epochs: 128
batch_size: 96
lr: 1.0e-3
lr_schedule: constant     # or cosine (conf/train/default.yaml)
checkpoint_every_steps: 500
amp: true                    # bf16 autocast on CUDA (ignored on the CPU)
rig_jitter: {zoom: 0.0, shift: 0.0}  # none: the paper's recipe (the laptop's is a departure)
web_hours: 10.0
web_seconds_per_hour: 3600.0
hours: [10.0, 30.0, 100.0]   # Fig. 7's x axis (10 .. 100 h)
closed_loop:                 # Table 5: NoCrash's 25 routes x 4 weathers, its timeout, no stuck cut-off.
  # The paper does not give its CARLA split sizes: the labelled Town 1 split is sized as Table 1's
  # source (nS-Boston, 13K), the unlabelled data the same per town, val a quarter of it.
  samples: {train: 13000, unlabelled: 13000, val: 3250}
  recovery: 0.5              # share of train / unlabelled scenes with expert noise injection (CIL)
  labels: centre             # recovery labels: the route's centre line (issue 13: the driven plan reaches 60 % SR)
  points_loss: 20.0          # image-plane L1 of the planner's points, x 20 (issue 13: without it 0 % SR)
  routes: 25
  weathers: null             # all four
  record: 2                  # the first n successes and n failures: mp4 + top-down PNG
  episode: {}
