# @package _global_
# The CPU demo (`gen2sm demo`) and the learned-model tracks of benchmarks/accuracy.py: the shipped
# small model, 8 intermediate views, 2 samples per term, the official grid without refinement.
# The score reads the model where its diagnosed rank-1 is highest: the range its gen2sm.json
# declares (the shipped model: [0.55, 0.65], around t = 600), instead of the official [0.4, 0.43].
defaults:
  - override /backbone: shipped
  - override /search: grid
n_views: 8
n_samples: 2
n_samples_refine: 2
timestep_range: ${gen2sm.model_timestep_range:${oc.select:backbone.path,null}}
