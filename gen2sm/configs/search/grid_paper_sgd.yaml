# The paper's grid (final elevation round +-10, +-20), then SGD refinement.
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    schedule: paper
  sgd:
    _target_: gen2sm.search.SGDRefine
    iterations: ${refine_iterations}
    lr: ${refine_lr}
    lr_radius: 1.0
    decay: 0.5
    decay_interval: 2
    interval: 2
    max_step: null
