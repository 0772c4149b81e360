# Successive halving over the official coarse grid with intermediate-view pruning (gen2sm.search.halving),
# no refinement: every coarse candidate on 3 spread intermediate views, the best 6 on 8
# (adding the views nearest the best candidate), azimuth rounds +-15 then +-5 in the 2 best azimuth
# basins on those 8, and the 2 basins' ends compared on 20 views (the decision a near-symmetric object
# makes hard); the elevation stays the given one. About 4% of the paper preset's rows (benchmarks/frontier.py).
# A benchmark config (benchmarks/frontier.py adds benchmarks/configs to the search path).
defaults:
  - stage/halving@strategies.halving   # the halving stage (benchmarks/configs/search/stage/halving.yaml)
  - _self_
_target_: gen2sm.search.Chain
