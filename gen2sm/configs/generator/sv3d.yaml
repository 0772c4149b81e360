# The intermediate views from SV3D_p (Stability AI): a 21-frame orbit of the reference at its elevation
# (gen2sm.generators.sv3d). Needs the reference's elevation (--ref-elevation or elevation=one2345).
# Weights: a LOCAL diffusers-format SV3D_p folder (unet/, vae/, image_encoder/; feature_extractor/ and
# scheduler/ optional), e.g. sv3d_p.safetensors converted with chenguolin/sv3d-diffusers'
# convert/convert_sv3d.py (or that repository's Hub copy); pass generator.path=DIR.
# Licence of the weights: Stability AI Non-Commercial Community License (LICENSE-SV3D).
_target_: gen2sm.generators.sv3d.SV3DGenerator.from_pretrained
path: ${weights_dir}/sv3d_p
dtype: float32
device: auto
steps: 50              # Euler steps (sgm 50; the port uses 25)
guidance_max: 2.5      # triangle guidance: 2.5 at frame 10 ...
guidance_min: 1.0      # ... 1.0 at frames 0 and 20
cond_aug: 1.0e-05      # noise level of the conditioning image
elevations: null       # null: the reference's elevation on every frame; else one value or 21 absolute elevations (degrees)
fov: 33.8              # training FOV as quoted in Stability-AI/generative-models#342 (unverified)
seed: ${seed}
decode_chunk: 7        # frames per VAE decoder call
