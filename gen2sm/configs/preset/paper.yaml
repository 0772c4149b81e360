# @package _global_
defaults:
  - override /search: grid_sgd   # the official refinement (SGD, learning rate 1400), for parity with the released code
# The official Gen2SM defaults: the released NAVI evaluation (N = 64 intermediate views as in the
# paper; M = 2 samples in search and refine; the official grid and its 4 SGD steps (search=grid_sgd); the
# official reading of the estimated camera: the looked-at camera has no roll).
n_views: 64
n_samples: 2
n_samples_refine: 2
upright: looked_at
