# Successive halving with view pruning (gen2sm.search.halving) then the bounded trust-region refinement
# (e.g. preset=fast n_views=64 search=halving_trust, the frontier's "halving_trust 64 views"): every
# coarse candidate on 4 spread intermediate views, the best 8 on 8, the best 4 on 16 (the added views
# nearest the best candidate), the official azimuth rounds in the 2 best azimuth
# basins on those 16, the official final elevation round; then 8 trust-region tries on every 4th view from the
# best and the other basin. About 14% of the paper preset's rows (benchmarks/frontier.py).
# A benchmark config (benchmarks/frontier.py adds benchmarks/configs to the search path).
defaults:
  - stage/halving@strategies.halving   # the halving stage (benchmarks/configs/search/stage/halving.yaml)
  - stage/trust@strategies.trust       # gen2sm's trust-region stage (gen2sm/configs/search/stage/trust.yaml)
  - _self_
_target_: gen2sm.search.Chain
strategies:
  halving:
    rungs: [4, 8, 16]
    keep: [8, 4]
    azimuth_rounds: [[-30.0, -15.0, 15.0, 30.0], [-10.0, -5.0, 5.0, 10.0]]   # the official rounds
    decide_terms: null   # the trust region's two starts make the decision between basins
    final_elevation_offsets: [-15.0, 15.0]   # the official final elevation round
  trust:
    iterations: 8
    term_stride: 4
