# @package _global_
# E2VG-style generate-and-match: generate the reference at each candidate, compare with the query.
# Not differentiable in the pose: use it with search=grid (or search=cma).
score:
  _target_: gen2sm.scores.GenerateMatchScore
  steps: 16
  guidance: 2.0
  batch_size: 32
  reference_input: generation
  seed: ${seed}
