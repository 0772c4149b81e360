# The fast and light presets' search (on 6 and 16 intermediate views): the official coarse-to-fine grid with its final elevation round, then a short
# bounded trust-region refinement (gen2sm.search.trust_region) from the best candidate alone: 6 tries, one
# loss-and-gradient evaluation per try on every other intermediate view, so the pose is not left on the
# grid's 5-degree azimuth and 15-degree elevation steps. About 5% and 13% of the paper preset's
# rows (benchmarks/frontier.py).
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    skip_when_confident: null   # see search/grid.yaml
    schedule: official
  trust:
    _target_: gen2sm.search.TrustRegionRefine
    iterations: 6
    step: 4.0
    min_step: 0.05
    max_step: 8.0
    grow: 2.0
    shrink: 0.25
    starts: 1
    term_stride: 2
    alternative_ratio: 4.0
    sphere_metric: true
    reset_cos: 1.0
    settle: 0.0   # early stop after two tries in a row with steps under this many degrees (0: never)
