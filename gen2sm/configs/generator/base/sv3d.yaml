# The settings SV3D_p's generators share: generator=sv3d (the published weights) and
# generator=sv3d_tiny_random (a tiny random model on the same code path) include this file.
dtype: float32
steps: 50              # Euler steps (sgm 50; the port uses 25)
guidance_max: 2.5      # triangle guidance: 2.5 at frame 10 ...
guidance_min: 1.0      # ... 1.0 at frames 0 and 20
cond_aug: 1.0e-05      # noise level of the conditioning image
elevations: null       # null: the reference's elevation on every frame; else one value or 21 absolute elevations (degrees)
fov: 33.8              # training FOV as quoted in Stability-AI/generative-models#342 (unverified)
seed: ${seed}          # seeds the generation (and a random model's weights)
decode_chunk: 7        # frames per VAE decoder call
