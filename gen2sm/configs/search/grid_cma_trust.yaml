# What score=one_side brings: the official grid with one azimuth round, its 2 best azimuth basins both
# refined (GridSearch.refine_alternatives: a near-symmetric object's mirror basin gets the same
# rounds), a local CMA-ES around the best (one-side's loss valleys run diagonally in (elevation,
# azimuth) and the grid may settle on a wrong elevation, which the CMA-ES's spread recovers), then
# the bounded trust-region refinement (gen2sm.search.trust_region) from the CMA-ES's best and the
# other basin when it starts within 4x; a rejected try whose step strayed over 60 degrees from
# steepest descent restarts its quasi-Newton model (reset_cos: 0.5). Its rows stay within those of grid_cma_sgd.
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    skip_when_confident: null   # see search/grid.yaml
    schedule: official
    azimuth_rounds: [[-30.0, -15.0, 15.0, 30.0]]
    keep: 2
    separation: 60.0
    refine_alternatives: true
    refine_all_elevations: true   # the azimuth round at every coarse elevation: one-side's basins are narrow
  cma:
    _target_: gen2sm.search.CMASearch
    iterations: 4
    popsize: 12
    sigma: 8.0
    stds: [1.0, 1.0]
    seed: 1
  trust:
    _target_: gen2sm.search.TrustRegionRefine
    iterations: 20
    step: 4.0
    min_step: 0.05
    max_step: 8.0
    grow: 2.0
    shrink: 0.25
    starts: 2
    term_stride: 1
    alternative_ratio: 4.0
    sphere_metric: true
    reset_cos: 0.5
    settle: 0.0   # early stop after two tries in a row with steps under this many degrees (0: never)
