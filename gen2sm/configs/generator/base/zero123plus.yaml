# The settings Zero123++'s generators share: generator=zero123plus (the published weights) and
# generator=zero123plus_tiny_random (a tiny random model on the same code path) include this file.
version: v1.2            # v1.1 or v1.2: the viewpoint table and field of view of the views (the weights do not say)
dtype: float32           # bfloat16 halves memory and time on recent GPUs (a float16 SD VAE can overflow)
steps: 28                # Euler-ancestral steps (official default 28; the README demo uses 75)
guidance: 4.0            # classifier-free guidance scale (official default)
seed: ${seed}            # seeds the generation (and a random model's weights)
timestep_spacing: trailing   # as the README sets it; null keeps the folder's scheduler config (linspace)
input_fill: null         # null: the reference as the scorer frames it; e.g. 0.75 re-pads it (gradio_app.py "Rescale")
