# Official coarse-to-fine grid, then SGD refinement (the paper preset's search).
defaults:
  - stage/grid@strategies.grid   # the grid stage (search/stage/grid.yaml)
  - _self_
  - stage/sgd@strategies.sgd     # the SGD stage (search/stage/sgd.yaml), after the stages above
_target_: gen2sm.search.Chain
