# A randomly initialised, tiny SV3D_p (gen2sm.generators.sv3d.random_components): the real code path on
# a CPU in seconds. Its views are noise. Needs the reference's elevation, like generator=sv3d.
_target_: gen2sm.generators.sv3d.SV3DGenerator.random
size: tiny
seed: ${seed}
dtype: float32
device: cpu
steps: 50
guidance_max: 2.5
guidance_min: 1.0
cond_aug: 1.0e-05
elevations: null
fov: 33.8
decode_chunk: 7
