# Successive halving over the official coarse grid with intermediate-view pruning (gen2sm.search.halving),
# no refinement: every coarse candidate on 3 spread intermediate views, the best 6 on 8
# (adding the views nearest the best candidate), azimuth rounds +-15 then +-5 in the 2 best azimuth
# basins on those 8, and the 2 basins' ends compared on 20 views (the decision a near-symmetric object
# makes hard); the elevation stays the given one. About 4% of the paper preset's rows (benchmarks/frontier.py).
_target_: gen2sm.search.Chain
strategies:
  halving:
    _target_: gen2sm.search.HalvingGridSearch
    schedule: official
    rungs: [3, 8]
    keep: [6]
    basins: 2
    separation: 60.0
    view_order: nearest
    decide_terms: 20
