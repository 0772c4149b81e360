# The official coarse-to-fine grid without its final elevation round (the search starts at a given or
# estimated elevation and keeps it): coarse elevations x azimuths every 45 degrees, then the azimuth
# rounds +-{15, 30} and +-{5, 10} at the best elevation.
# A benchmark config (benchmarks/frontier.py adds benchmarks/configs to the search path).
defaults:
  - stage/grid@strategies.grid   # gen2sm's grid stage (gen2sm/configs/search/stage/grid.yaml)
  - _self_
_target_: gen2sm.search.Chain
strategies:
  grid:
    final_elevation_offsets: []
