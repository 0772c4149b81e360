# @package _global_
defaults:
  - override /search: grid   # the search this score can run (no gradients), unless search=... names another
  - _self_
# E2VG-style generate-and-match: generate the reference at each candidate, compare with the query.
# Not differentiable in the pose, so it brings the official grid without refinement; a search with a
# gradient stage (sgd, trust) is refused when the config is composed.
score:
  _target_: gen2sm.scores.GenerateMatchScore
  steps: 16
  guidance: 2.0
  batch_size: 32
  reference_input: generation
  seed: ${seed}
