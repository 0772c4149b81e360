# The intermediate views from SV3D_p (Stability AI): a 21-frame orbit of the reference at its elevation
# (gen2sm.generators.sv3d). Needs the reference's elevation (--ref-elevation or elevation=one2345).
# Weights: a LOCAL diffusers-format SV3D_p folder (unet/, vae/, image_encoder/; feature_extractor/ and
# scheduler/ optional), e.g. sv3d_p.safetensors converted with chenguolin/sv3d-diffusers'
# convert/convert_sv3d.py (or that repository's Hub copy); pass generator.path=DIR.
# Licence of the weights: Stability AI Non-Commercial Community License (LICENSE-SV3D).
defaults:
  - base/sv3d@_here_   # the settings shared with sv3d_tiny_random (generator/base/sv3d.yaml)
  - _self_
_target_: gen2sm.generators.sv3d.SV3DGenerator.from_pretrained
path: ${weights_dir}/sv3d_p
device: auto
