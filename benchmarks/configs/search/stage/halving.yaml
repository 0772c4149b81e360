# The successive-halving stage (gen2sm.search.HalvingGridSearch) of the benchmark searches: every coarse
# candidate on 3 spread intermediate views, the best 6 on 8, the 2 best azimuth basins' ends compared on 20.
_target_: gen2sm.search.HalvingGridSearch
schedule: official
rungs: [3, 8]
keep: [6]
basins: 2
separation: 60.0
view_order: nearest
decide_terms: 20
