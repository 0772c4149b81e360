# The default search (every preset but paper): the official coarse-to-fine grid without its last
# azimuth round (+-5, +-10) and its final elevation round (+-15): the refinement does their job,
# keeping its best 2 azimuth basins, then the bounded trust-region refinement
# (gen2sm.search.trust_region): BFGS steps in degrees of arc whatever the loss scale, never uphill;
# 13 tries in all, shared with the second basin when it starts within 4x of the first (which may use
# 9, and leaves the second what it does not use); one loss-and-gradient evaluation per start and per
# try, on every other intermediate view; a rejected try restarts its quasi-Newton model (reset_cos: 1,
# as half the views' gradients are noisy). Its rows stay within those of the official grid_sgd
# (benchmarks/rows_per_query.py).
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    skip_when_confident: null   # see search/grid.yaml
    schedule: official
    azimuth_rounds: [[-30.0, -15.0, 15.0, 30.0]]
    final_elevation_offsets: []
    keep: 2
    separation: 60.0
  trust:
    _target_: gen2sm.search.TrustRegionRefine
    iterations: 13
    step: 4.0
    min_step: 0.05
    max_step: 8.0
    grow: 2.0
    shrink: 0.25
    starts: 2
    term_stride: 2
    alternative_ratio: 4.0
    sphere_metric: true
    reset_cos: 1.0
    settle: 0.0   # early stop after two tries in a row with steps under this many degrees (0: never)
