# Official coarse-to-fine grid, then SGD refinement (the default).
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    schedule: official
  sgd:
    _target_: gen2sm.search.SGDRefine
    iterations: ${refine_iterations}
    lr: ${refine_lr}
    lr_radius: 1.0
    decay: 0.5
    decay_interval: 2
    interval: 2
    max_step: null
