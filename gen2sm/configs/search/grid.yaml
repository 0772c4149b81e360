# Official coarse-to-fine grid only (no refinement).
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    schedule: official
