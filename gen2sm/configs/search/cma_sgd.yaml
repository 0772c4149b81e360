# CMA-ES (pycma, batched asks), then SGD refinement.
defaults:
  - _self_
  - stage/sgd@strategies.sgd   # the SGD stage (search/stage/sgd.yaml), after the stages above
_target_: gen2sm.search.Chain
strategies:
  cma:
    _target_: gen2sm.search.CMASearch
    iterations: 12
    popsize: 16
    sigma: 30.0
    stds: [0.5, 2.0]
    seed: 1
