# Official coarse-to-fine grid only (no refinement).
defaults:
  - stage/grid@strategies.grid   # the grid stage (search/stage/grid.yaml)
  - _self_
_target_: gen2sm.search.Chain
