# @package _global_
# Gen2SM's two-side score as the paper writes it (Eq. 5): the query->view direction only in search.
refine_lr: 1400.0   # SGD learning rate matched to this score's loss scale: official Gen2SM value (sum over the intermediate views of a step)
score:
  _target_: gen2sm.scores.TwoSideScore
  n_views: ${n_views}
  n_samples: ${n_samples}
  n_samples_refine: ${n_samples_refine}
  directions: query_to_view
  directions_refine: both
  timestep_range: [0.4, 0.43]
  chunk_rows: ${chunk_rows}
  grad_chunk_rows: ${grad_chunk_rows}
  reference_input: generation
  seed: ${seed}
  encode_batch: 16
  generation:
    steps: 50
    guidance: 3.0
    eta: 1.0
    batch_size: 32
