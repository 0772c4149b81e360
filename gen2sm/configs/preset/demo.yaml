# @package _global_
# The CPU demo (`gen2sm demo`) and the learned-model tracks of benchmarks/accuracy.py: the shipped
# small model, 8 intermediate views, 2 samples per term, the official grid without refinement.
# The shipped model's pose sensitivity is largest around t = 600 (its model card), so the score
# samples t in [550, 650] instead of the official [400, 430] of the Zero123 presets.
defaults:
  - override /backbone: shipped
  - override /search: grid
n_views: 8
n_samples: 2
n_samples_refine: 2
refine_iterations: 4
timestep_range: [0.55, 0.65]
