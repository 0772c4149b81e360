# The official coarse-to-fine grid without its final elevation round (the search starts at a given or
# estimated elevation and keeps it): coarse elevations x azimuths every 45 degrees, then the azimuth
# rounds +-{15, 30} and +-{5, 10} at the best elevation.
_target_: gen2sm.search.Chain
strategies:
  grid:
    _target_: gen2sm.search.GridSearch
    skip_when_confident: null   # see search/grid.yaml
    schedule: official
    final_elevation_offsets: []
