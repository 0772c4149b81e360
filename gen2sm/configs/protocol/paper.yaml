# @package _global_
# The paper protocol's fixed settings (gen2sm eval --protocol paper; gen2sm.eval.protocol): the
# reference's elevation, and the query's starting one, estimated by One-2-3-45 as the authors' code
# does. What depends on the dataset (the repeats by dataset kind, ONE2345_REPEATS) and what the
# runner does (no ground-truth elevations, the query with the reference's intrinsics, LoFTR when a
# weights file is given) are set in gen2sm/eval/protocol.py.
defaults:
  - override /elevation: one2345
elevation:
  search: official         # polar 11..81 by 10 (elevations 79..9), then best-9..best+10 by 1 without 80
  steps: 75                # DDIM "75" of the LDM sampler (77 steps)
  step_spacing: ldm
  guidance: 3.0
  eta: 1.0
  offset: 10.0             # the four views at +-10 degrees
  drop: repeats            # a repeat with a pair of views without matches is left out
  min_matches: 1
  translation: hypothesis  # the hypothesised cameras' poses used as they are
  use_image: false         # only the four generated views are matched
  focal: 1.09375           # Zero123's nominal intrinsics for them: f = 280 px at 256 px
  fallback: 45.0           # when nothing matches
  matcher: sift            # LoFTR instead when a weights file is given (gen2sm eval --loftr-weights)
