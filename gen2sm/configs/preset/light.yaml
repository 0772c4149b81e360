# @package _global_
# The light version (the paper's: "intermediate viewpoint pruning", 14% of the full time): the paper's
# 64 intermediate views, one sample per term, successive halving over the coarse grid with view
# pruning, then a short trust-region refinement (search=halving_trust). About 14% of the paper
# preset's rows per query; rows and accuracy beside paper and fast in benchmarks/frontier.py.
defaults:
  - override /search: halving_trust
n_views: 64
n_samples: 1
n_samples_refine: 1
score_at_pose: false   # PoseEstimate.score is nan: the full-term score of the returned pose is not spent
