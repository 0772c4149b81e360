# @package _global_
# A light setting: half the intermediate views, one sample per term (with the default search, grid_trust).
n_views: 32
n_samples: 1
n_samples_refine: 1
