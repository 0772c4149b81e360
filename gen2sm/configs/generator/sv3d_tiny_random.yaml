# A randomly initialised, tiny SV3D_p (gen2sm.generators.sv3d.random_components): the real code path on
# a CPU in seconds. Its views are noise. Needs the reference's elevation, like generator=sv3d.
defaults:
  - base/sv3d@_here_   # the settings of generator=sv3d (generator/base/sv3d.yaml)
  - _self_
_target_: gen2sm.generators.sv3d.SV3DGenerator.random
size: tiny
device: cpu
