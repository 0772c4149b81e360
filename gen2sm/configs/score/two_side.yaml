# @package _global_
# Gen2SM's two-side score, official variant: both directions (query->view and view->query).
score:
  _target_: gen2sm.scores.TwoSideScore
  generator: ${generator}   # the intermediate views (generator=...: backbone, zero123plus, sv3d, files)
  n_samples: ${n_samples}
  n_samples_refine: ${n_samples_refine}
  directions: both
  directions_refine: both
  timestep_range: ${timestep_range}
  weighting: ${weighting}
  chunk_rows: ${chunk_rows}
  grad_chunk_rows: ${grad_chunk_rows}
  max_memory_gb: ${max_memory_gb}
  pack_blocks: ${pack_blocks}
  reference_input: generation
  seed: ${seed}
  encode_batch: 16
