# @package _global_
# Gen2SM's two-side score, official variant: both directions (query->view and view->query).
score:
  _target_: gen2sm.scores.TwoSideScore
  n_views: ${n_views}
  n_samples: ${n_samples}
  n_samples_refine: ${n_samples_refine}
  directions: both
  directions_refine: both
  timestep_range: ${timestep_range}
  weighting: ${weighting}
  chunk_rows: ${chunk_rows}
  grad_chunk_rows: ${grad_chunk_rows}
  reference_input: generation
  seed: ${seed}
  encode_batch: 16
  band: [0.0, 90.0]   # elevations of the intermediate views (official: upper hemisphere); [-90, 90] for views from below
  generation:
    steps: 50
    guidance: 3.0
    eta: 1.0
    batch_size: 32
