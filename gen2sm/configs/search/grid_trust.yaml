# Official coarse-to-fine grid keeping its best 2 azimuth basins, then the bounded degree-step
# refinement (gen2sm.search.trust_region): steps in degrees whatever the loss scale, never uphill.
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    schedule: official
    keep: 2
    separation: 60.0
  trust:
    _target_: gen2sm.search.TrustRegionRefine
    iterations: 8
    step: 2.0
    min_step: 0.05
    max_step: 8.0
    grow: 2.0
    shrink: 0.25
    starts: 2
