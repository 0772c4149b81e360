# Official coarse-to-fine grid, then SGD refinement (the paper preset's search).
defaults:
  - _self_
  - stage/sgd@strategies.sgd   # the SGD stage (search/stage/sgd.yaml), after the stages above
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    skip_when_confident: null   # see search/grid.yaml
    schedule: official
