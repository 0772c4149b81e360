# @package _global_
# The fast version: the paper's light version's "intermediate viewpoint pruning" taken to 6 intermediate
# views (generated once per reference: a tenth of the paper preset's generations), one sample per term,
# the official grid with its final elevation round, then 6 trust-region tries on every other view
# (search=grid_fast_trust). About 5% of the paper preset's rows per query; rows and accuracy beside paper
# and light in benchmarks/frontier.py (the grid alone, search=grid, and the grid without its final
# elevation round, the benchmark's search=grid_fast, are its rows "grid 6 views" and "grid_fast 6 views" there).
defaults:
  - override /search: grid_fast_trust
n_views: 6
n_samples: 1
n_samples_refine: 1
score_at_pose: false   # PoseEstimate.score is nan: the full-term score of the returned pose is not spent
