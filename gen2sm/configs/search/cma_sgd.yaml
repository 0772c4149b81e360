# CMA-ES (pycma, batched asks), then SGD refinement.
defaults:
  - stage/cma@strategies.cma     # the CMA-ES stage (search/stage/cma.yaml)
  - _self_
  - stage/sgd@strategies.sgd     # the SGD stage (search/stage/sgd.yaml), after the stages above
_target_: gen2sm.search.Chain
