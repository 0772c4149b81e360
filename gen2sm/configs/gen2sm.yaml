# Primary config of gen2sm. Compose it with `Gen2SM.from_config(NAME, overrides=[...])` or
# `gen2sm estimate ... --config NAME KEY=VALUE ...`; NAME picks a preset (preset/NAME.yaml).
#
# Groups choose implementations:   backbone=...  generator=...  score=...  search=...  elevation=...  roll=...  initializer=...  masker=...
# Top-level knobs are shared by the implementations and set by presets (a search's own settings,
# e.g. search.strategies.sgd.iterations, live in its node):
defaults:
  - _self_
  - backbone: zero123_105000
  - generator: backbone  # what makes the two-side score's intermediate views (zero123plus, sv3d, files)
  - search: grid_trust  # the paper preset brings the official grid_sgd
  - elevation: given
  - roll: none          # roll=grid also searches the query's in-plane roll
  - initializer: none   # initializer=essential (or vggt) proposes starting viewpoints to the search
  - masker: grabcut     # the automatic mask of a photo with no alpha and no white background (--ref-mask auto)
  - preset: paper
  - score: two_side     # after the preset: a score may choose the search it needs (score/one_side.yaml)

n_views: 64            # N, intermediate views of generator=backbone (two-side score)
n_samples: 2           # M in search stages
n_samples_refine: 2    # M in refine stages
timestep_range: [0.4, 0.43]   # fractions of the schedule of the denoiser scores' fixed timesteps (official)
weighting: eps         # denoiser scores' row weighting: eps (paper, official) or x0 (eps-MSE x (1 - abar) / abar)
chunk_rows: 256        # denoiser rows per model call
grad_chunk_rows: 32    # rows per model call with gradients (refinement keeps their activations)
pack_blocks: false     # both directions of the two-side score in the same model calls (fewer, fuller calls: a GPU saving)
max_memory_gb: null    # a GPU memory budget (GB, weights included): rows per call chosen to fit it, the two above as limits
seed: 0                # every random draw (noise, generation, posterior samples)
progress: true         # progress bars on long work
weights_dir: ${oc.env:GEN2SM_WEIGHTS,weights}   # where backbone configs look for weight folders
score_at_pose: true    # score the returned pose on every term (PoseEstimate.score); light and fast save those rows
upright: image         # the estimated camera's roll: image (the original image is upright) or looked_at (official; preset=paper)
bounds:
  elevation: [-90.0, 90.0]
