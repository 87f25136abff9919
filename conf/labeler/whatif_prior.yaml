# What-if queries drawn from the labelled source's empirical (speed, command) distribution.
defaults: [whatif_uniform]
name: whatif_prior
