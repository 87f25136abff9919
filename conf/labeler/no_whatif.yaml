# Self-training without what-if: one query per frame, its speed and command from visual odometry.
defaults: [whatif_uniform]
name: no_whatif
queries: 1
