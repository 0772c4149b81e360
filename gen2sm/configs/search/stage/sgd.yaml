# The SGD refinement stage (gen2sm.search.SGDRefine, the official one): 4 steps at learning rate 1400
# (degrees per unit gradient of the official two-side loss; an objective on another scale declares
# the factor, e.g. one-side's 64), halved every second step, on alternating halves of the terms.
# The searches ending in SGD include it through their defaults list.
_target_: gen2sm.search.SGDRefine
iterations: 4
lr: 1400.0
lr_radius: 1.0
decay: 0.5
decay_interval: 2
interval: 2
max_step: null
