# Official coarse-to-fine grid, then a local CMA-ES around its result, then SGD refinement.
# The local CMA-ES follows loss valleys that run diagonally in (elevation, azimuth), which the
# grid's axis-aligned rounds and a few SGD steps do not (seen with the one-side score).
defaults:
  - stage/grid@strategies.grid   # the grid stage (search/stage/grid.yaml)
  - stage/cma@strategies.cma     # the CMA-ES stage (search/stage/cma.yaml)
  - _self_
  - stage/sgd@strategies.sgd     # the SGD stage (search/stage/sgd.yaml), after the stages above
_target_: gen2sm.search.Chain
strategies:
  cma:                           # local: a small spread around the grid's result
    iterations: 6
    popsize: 12
    sigma: 8.0
    stds: [1.0, 1.0]
