# The default search (every preset but paper): the official coarse-to-fine grid without its last
# azimuth round (+-5, +-10) and its final elevation round (+-15): the refinement does their job,
# keeping its best 2 azimuth basins, then the bounded trust-region refinement
# (search/stage/trust.yaml): BFGS steps in degrees of arc whatever the loss scale, never uphill;
# 13 tries in all, shared with the second basin when it starts within 4x of the first (which may use
# 9, and leaves the second what it does not use); one loss-and-gradient evaluation per start and per
# try, on every other intermediate view; a rejected try restarts its quasi-Newton model (reset_cos: 1,
# as half the views' gradients are noisy). Its rows stay within those of the official grid_sgd
# (benchmarks/rows_per_query.py).
defaults:
  - stage/grid@strategies.grid     # the grid stage (search/stage/grid.yaml)
  - stage/trust@strategies.trust   # the trust-region stage (search/stage/trust.yaml), its defaults
  - _self_
_target_: gen2sm.search.Chain
strategies:
  grid:
    azimuth_rounds: [[-30.0, -15.0, 15.0, 30.0]]
    final_elevation_offsets: []
    keep: 2
    separation: 60.0
