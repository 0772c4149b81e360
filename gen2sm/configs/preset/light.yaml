# @package _global_
# A light setting: half the intermediate views, one sample per term, three refinement steps.
n_views: 32
n_samples: 1
n_samples_refine: 1
refine_iterations: 3
