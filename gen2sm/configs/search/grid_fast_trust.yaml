# The fast and light presets' search (on 6 and 16 intermediate views): the official coarse-to-fine grid with its final elevation round, then a short
# bounded trust-region refinement (search/stage/trust.yaml) from the best candidate alone: 6 tries, one
# loss-and-gradient evaluation per try on every other intermediate view, so the pose is not left on the
# grid's 5-degree azimuth and 15-degree elevation steps. About 5% and 13% of the paper preset's
# rows (benchmarks/frontier.py).
defaults:
  - stage/grid@strategies.grid     # the grid stage (search/stage/grid.yaml)
  - stage/trust@strategies.trust   # the trust-region stage (search/stage/trust.yaml)
  - _self_
_target_: gen2sm.search.Chain
strategies:
  trust:
    iterations: 6
    starts: 1
