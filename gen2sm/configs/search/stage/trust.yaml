# The bounded trust-region refinement stage (gen2sm.search.TrustRegionRefine): BFGS steps in degrees
# of arc whatever the loss scale, never uphill; one loss-and-gradient evaluation per start and per try,
# on every term_stride-th intermediate view; a second start (the grid's other basin) when it starts
# within alternative_ratio of the first; a rejected try whose step strayed more than acos(reset_cos)
# from steepest descent restarts its quasi-Newton model. The searches ending in it include it through
# their defaults list (before _self_, so that their own values win) and set what they change.
_target_: gen2sm.search.TrustRegionRefine
iterations: 13
step: 4.0
min_step: 0.05
max_step: 8.0
grow: 2.0
shrink: 0.25
starts: 2
term_stride: 2
alternative_ratio: 4.0
sphere_metric: true
reset_cos: 1.0
settle: 0.0   # early stop after two tries in a row with steps under this many degrees (0: never)
