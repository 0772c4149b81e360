# CMA-ES (pycma, batched asks), then SGD refinement.
_target_: gen2sm.search.Chain
strategies:
  cma:
    _target_: gen2sm.search.CMASearch
    iterations: 12
    popsize: 16
    sigma: 30.0
    stds: [0.5, 2.0]
    seed: 1
  sgd:
    _target_: gen2sm.search.SGDRefine
    iterations: ${refine_iterations}
    lr: ${refine_lr}
    lr_radius: 1.0
    decay: 0.5
    decay_interval: 2
    interval: 2
    max_step: null
