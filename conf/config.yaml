# The root config of `python -m selfd.sweep`, `python -m selfd.train` and `python -m selfd.evaluate`.
# A table (`+table=<name>`, conf/table/) turns this into cells: one composition per row and seed.
# Later entries win: the profile (last) sets the scale knobs the groups interpolate.
defaults:
  - _self_
  - data: synthetic
  - model: bev_multi
  - train: default
  - labeler: whatif_uniform
  - executor: local
  - profile: laptop

seeds: 1                     # every cell runs this many times (seeds seed, seed+1, ...)
seed: 0                      # training seed of a cell (the world's data seed is data.seed)
rows: null                   # a list of row names to run only those rows of the table(s)
source: nuscenes_boston      # the dataset a cell trains on (a key of data.datasets)
targets: [nuscenes_singapore]  # the datasets a cell is evaluated on (their val split)
eval_image: real             # what an evaluation shows the planner: real | grey (every image mid-grey,
                             # the same weights: the control of what its score owes to the image)

selfd:                       # the SelfD recipe (selfd/sweep/recipes.py)
  unlabelled: web            # the dataset whose frames are pseudo-labelled (never a target)
  iterations: 1              # teacher -> label -> pre-train -> fine-tune, repeated this often
  evaluate: finetuned        # which student of the last iteration a row evaluates: pretrained | finetuned

fixmatch:                    # FixMatch baseline (selfd/train/fixmatch.py FixMatchConfig)
  ratio: 1.0                 # unlabelled frames per labelled sample (FixMatch's mu)
  threshold: 0.9             # weak-view sigmoid(quality) above which its plan is a target
  weight: 1.0                # lambda_u
  v_max: 12.0                # m/s, the unlabelled frames' query speeds ~ U[0, v_max]

subsets:                     # condition subsets every evaluation reports beside "all"
  day: time_of_day==day
  dusk: time_of_day==dusk
  night: time_of_day==night
  clear: weather==clear
  cloudy: weather==cloudy
  rain: weather==rain

cache_dir: ${abspath:cache}                    # stage outputs: cache/<stage>/<key>/
tracking_uri: sqlite:///${abspath:mlflow.db}   # MLflow; the database is created before workers start

runtime:                     # how stages run; never part of a cache key or a cell's identity
  device: auto               # auto | cpu | cuda
  prepare_workers: 2         # processes that render a world split
  num_workers: 0             # DataLoader workers of training
  eval_batch_size: 64
  channels_last: true        # NHWC training: +12-16 % samples/s for the laptop planner on CPU (bench_train)
  threads: null              # torch threads per stage process (null: torch's default)

hydra:
  job:
    name: sweep
    chdir: false             # outputs go to the absolute paths above, not a per-run cwd
  run:
    # seconds-resolution names collide when sweeps start together: add a unique id
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}-${selfd_uid:}

closed_loop:                 # Table 5 (selfd/sweep/closed_loop_cells.py); override nested knobs as profile.closed_loop.*
  suite: nocrash_regular     # selfd/evaluate/suites.py: towns, 25 routes each, 4 weathers
  train_town: town1          # labelled data (train weathers) and the teacher
  test_town: town2           # the routes driven and the labelled split of open-loop ADE / FDE
  unlabelled: null           # towns whose unlabelled frames a SelfD row pseudo-labels (null: no SelfD)
  policy: planner            # planner (trained by the row) | expert (the world's expert: no training, the upper bound)
  samples: ${profile.closed_loop.samples}    # per town and split: train | unlabelled | val
  recovery: ${profile.closed_loop.recovery}  # share of recovery scenes (expert noise injection) in train | unlabelled
  labels: ${profile.closed_loop.labels}      # the recovery scenes' labels: driven | centre (the route's centre line)
  points_loss: ${profile.closed_loop.points_loss}  # weight of the image-point loss (train.lambda_points); null: none
  epochs: ${oc.select:profile.closed_loop.epochs,null}  # Table 5's training epochs (null: the profile's)
  routes: ${profile.closed_loop.routes}      # the test town's first n fixed routes (NoCrash: 25; more drawn alike) ...
  weathers: ${profile.closed_loop.weathers}  # ... each in these weathers (null: all four)
  record: ${profile.closed_loop.record}      # the first n successes and n failures get an mp4 and a top-down PNG
  episode: ${profile.closed_loop.episode}    # ClosedLoopConfig fields (+profile.closed_loop.episode.<field>=...)
