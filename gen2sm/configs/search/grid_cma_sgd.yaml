# Official coarse-to-fine grid, then a local CMA-ES around its result, then SGD refinement.
# The local CMA-ES follows loss valleys that run diagonally in (elevation, azimuth), which the
# grid's axis-aligned rounds and a few SGD steps do not (seen with the one-side score).
defaults:
  - _self_
  - stage/sgd@strategies.sgd   # the SGD stage (search/stage/sgd.yaml), after the stages above
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    skip_when_confident: null   # see search/grid.yaml
    schedule: official
  cma:
    _target_: gen2sm.search.CMASearch
    iterations: 6
    popsize: 12
    sigma: 8.0
    stds: [1.0, 1.0]
    seed: 1
