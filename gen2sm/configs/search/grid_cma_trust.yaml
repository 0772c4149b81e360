# What score=one_side brings: the official grid with one azimuth round, its 2 best azimuth basins both
# refined (GridSearch.refine_alternatives: a near-symmetric object's mirror basin gets the same
# rounds), a local CMA-ES around the best (one-side's loss valleys run diagonally in (elevation,
# azimuth) and the grid may settle on a wrong elevation, which the CMA-ES's spread recovers), then
# the bounded trust-region refinement (gen2sm.search.trust_region) from the CMA-ES's best and the
# other basin when it starts within 4x; a rejected try whose step strayed over 60 degrees from
# steepest descent restarts its quasi-Newton model (reset_cos: 0.5). Its rows stay within those of grid_cma_sgd.
defaults:
  - stage/grid@strategies.grid     # the grid stage (search/stage/grid.yaml)
  - stage/cma@strategies.cma       # the CMA-ES stage (search/stage/cma.yaml)
  - stage/trust@strategies.trust   # the trust-region stage (search/stage/trust.yaml)
  - _self_
_target_: gen2sm.search.Chain
strategies:
  grid:
    azimuth_rounds: [[-30.0, -15.0, 15.0, 30.0]]
    keep: 2
    separation: 60.0
    refine_alternatives: true
    refine_all_elevations: true   # the azimuth round at every coarse elevation: one-side's basins are narrow
  cma:                             # local: a small spread around the grid's result
    iterations: 4
    popsize: 12
    sigma: 8.0
    stds: [1.0, 1.0]
  trust:
    iterations: 20
    term_stride: 1
    reset_cos: 0.5
