# A randomly initialised, tiny Zero123++ (gen2sm.generators.zero123plus.random_components): the real code
# path (reference attention, ramp conditioning, Euler ancestral, tiling, framing) on a CPU in seconds, with
# 32-px tiles. Its views are noise. Needs the reference's elevation, like generator=zero123plus.
defaults:
  - base/zero123plus@_here_   # the settings of generator=zero123plus (generator/base/zero123plus.yaml)
  - _self_
_target_: gen2sm.generators.zero123plus.Zero123PlusGenerator.random
size: tiny
device: cpu
