# @package _global_
# The light version (the paper's: "intermediate viewpoint pruning", 14% of the full time): 16 of the
# paper's 64 intermediate views (generated once per reference), one sample per term, the fast preset's
# search (search=grid_fast_trust: the official grid with its final elevation round, then 6 trust-region
# tries on every other view). About 13% of the paper preset's rows per query; rows and accuracy beside
# paper and fast in benchmarks/frontier.py.
defaults:
  - override /search: grid_fast_trust
n_views: 16
n_samples: 1
n_samples_refine: 1
score_at_pose: false   # PoseEstimate.score is nan: the full-term score of the returned pose is not spent
