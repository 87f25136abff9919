# The root config of `python -m selfd.sweep`, `python -m selfd.train` and `python -m selfd.evaluate`.
# A table (`+table=<name>`, conf/table/) turns this into cells: one composition per row and seed.
# Later entries win: the profile (last) sets the scale knobs the groups interpolate.
defaults:
  - _self_
  - data: synthetic
  - model: bev_multi
  - train: default
  - executor: local
  - profile: laptop

seeds: 1                     # every cell runs this many times (seeds seed, seed+1, ...)
seed: 0                      # training seed of a cell (the world's data seed is data.seed)
rows: null                   # a list of row names to run only those rows of the table(s)
source: nuscenes_boston      # the dataset a cell trains on (a key of data.datasets)
targets: [nuscenes_singapore]  # the datasets a cell is evaluated on (their val split)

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
  channels_last: false
  threads: null              # torch threads per stage process (null: torch's default)

hydra:
  job:
    name: sweep
    chdir: false             # outputs go to the absolute paths above, not a per-run cwd
  run:
    # seconds-resolution names collide when sweeps start together: add a unique id
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}-${selfd_uid:}
