# The intermediate views from Zero123++ (sudo-ai): six views at fixed viewpoints (azimuths 30, 90, ..., 330
# relative to the reference; absolute elevations 20/-10 in v1.2, 30/-20 in v1.1), each framed like a query
# (gen2sm.generators.zero123plus). Needs the reference's elevation (--ref-elevation or elevation=one2345).
# Weights: a LOCAL folder in the published diffusers layout. Get it with
#   huggingface-cli download sudo-ai/zero123plus-v1.2 --local-dir DIR
# (or sudo-ai/zero123plus-v1.1 with generator.version=v1.1) and pass generator.path=DIR.
# Licence of the weights: CC-BY-NC-4.0 (zero123plus README; the v1.1 Hub card says openrail).
defaults:
  - base/zero123plus@_here_   # the settings shared with zero123plus_tiny_random (generator/base/zero123plus.yaml)
  - _self_
_target_: gen2sm.generators.zero123plus.Zero123PlusGenerator.from_pretrained
path: ${weights_dir}/zero123plus-v1.2
device: auto             # cuda when available
tile_size: 320           # side of one output tile (a 640 x 960 mosaic of 3 rows x 2 columns)
