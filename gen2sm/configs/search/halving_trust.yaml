# Successive halving with view pruning (gen2sm.search.halving) then the bounded trust-region refinement
# (e.g. preset=fast n_views=64 search=halving_trust, the frontier's "halving_trust 64 views"): every
# coarse candidate on 4 spread intermediate views, the best 8 on 8, the best 4 on 16 (the added views
# nearest the best candidate), the official azimuth rounds in the 2 best azimuth
# basins on those 16, the official final elevation round; then 8 trust-region tries on every 4th view from the
# best and the other basin. About 14% of the paper preset's rows (benchmarks/frontier.py).
_target_: gen2sm.search.Chain
strategies:
  halving:
    _target_: gen2sm.search.HalvingGridSearch
    schedule: official
    rungs: [4, 8, 16]
    keep: [8, 4]
    basins: 2
    separation: 60.0
    view_order: nearest
    azimuth_rounds: [[-30.0, -15.0, 15.0, 30.0], [-10.0, -5.0, 5.0, 10.0]]   # the official rounds
    decide_terms: null   # the trust region's two starts make the decision between basins
    final_elevation_offsets: [-15.0, 15.0]   # the official final elevation round
  trust:
    _target_: gen2sm.search.TrustRegionRefine
    iterations: 8
    step: 4.0
    min_step: 0.05
    max_step: 8.0
    grow: 2.0
    shrink: 0.25
    starts: 2
    term_stride: 4
    alternative_ratio: 4.0
    sphere_metric: true
    reset_cos: 1.0
    settle: 0.0   # early stop after two tries in a row with steps under this many degrees (0: never)
