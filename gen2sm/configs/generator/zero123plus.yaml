# The intermediate views from Zero123++ (sudo-ai): six views at fixed viewpoints (azimuths 30, 90, ..., 330
# relative to the reference; absolute elevations 20/-10 in v1.2, 30/-20 in v1.1), each framed like a query
# (gen2sm.generators.zero123plus). Needs the reference's elevation (--ref-elevation or elevation=one2345).
# Weights: a LOCAL folder in the published diffusers layout. Get it with
#   huggingface-cli download sudo-ai/zero123plus-v1.2 --local-dir DIR
# (or sudo-ai/zero123plus-v1.1 with generator.version=v1.1) and pass generator.path=DIR.
# Licence of the weights: CC-BY-NC-4.0 (zero123plus README; the v1.1 Hub card says openrail).
_target_: gen2sm.generators.zero123plus.Zero123PlusGenerator.from_pretrained
path: ${weights_dir}/zero123plus-v1.2
version: v1.2            # v1.1 or v1.2: the viewpoint table and field of view of the views (the weights do not say)
dtype: float32           # bfloat16 halves memory and time on recent GPUs (a float16 SD VAE can overflow)
device: auto             # cuda when available
steps: 28                # Euler-ancestral steps (official default 28; the README demo uses 75)
guidance: 4.0            # classifier-free guidance scale (official default)
seed: ${seed}
timestep_spacing: trailing   # as the README sets it; null keeps the folder's scheduler config (linspace)
tile_size: 320           # side of one output tile (a 640 x 960 mosaic of 3 rows x 2 columns)
input_fill: null         # null: the reference as the scorer frames it; e.g. 0.75 re-pads it (gradio_app.py "Rescale")
