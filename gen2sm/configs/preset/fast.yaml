# @package _global_
# The fast version: the paper's light version's "intermediate viewpoint pruning" taken to 6 intermediate
# views (generated once per reference: a tenth of the paper preset's generations), one sample per term,
# and the official grid without refinement or final elevation round (search=grid_fast). About 5% of the
# paper preset's rows per query; rows and accuracy beside paper and light in benchmarks/frontier.py
# (the successive-halving search over the 64 views at the same rows, search=halving, lost more there).
defaults:
  - override /search: grid_fast
n_views: 6
n_samples: 1
n_samples_refine: 1
score_at_pose: false   # PoseEstimate.score is nan: the full-term score of the returned pose is not spent
