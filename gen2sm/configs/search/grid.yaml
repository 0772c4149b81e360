# Official coarse-to-fine grid only (no refinement).
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    skip_when_confident: null   # an initializer's first proposal at least this confident: start from it, no coarse grid
    schedule: official
