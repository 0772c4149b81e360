# @package _global_
defaults:
  - override /search: grid_cma_trust   # the search this score needs, unless search=... names another
  - _self_
# The naive one-side residual (ID-Pose style): noise the query, predict it from the reference.
# Its loss valleys run diagonally in (elevation, azimuth), so it brings search=grid_cma_trust (a local
# CMA-ES between the grid and the bounded refinement; benchmarks/oracle_accuracy.py) unless a
# search=... is named.
score:
  _target_: gen2sm.scores.OneSideScore
  n_samples: ${n_samples}
  n_samples_refine: ${n_samples_refine}
  timestep_range: ${timestep_range}
  weighting: ${weighting}
  chunk_rows: ${chunk_rows}
  grad_chunk_rows: ${grad_chunk_rows}
  max_memory_gb: ${max_memory_gb}
  reference_input: generation
  seed: ${seed}
