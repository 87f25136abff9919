# No teacher: the visual-odometry trajectory is the label ("SelfD (VO)").
defaults: [whatif_uniform]
name: vo
queries: 1
