# A randomly initialised, tiny Zero123++ (gen2sm.generators.zero123plus.random_components): the real code
# path (reference attention, ramp conditioning, Euler ancestral, tiling, framing) on a CPU in seconds, with
# 32-px tiles. Its views are noise. Needs the reference's elevation, like generator=zero123plus.
_target_: gen2sm.generators.zero123plus.Zero123PlusGenerator.random
size: tiny
seed: ${seed}            # seeds the weights and the generation
version: v1.2
dtype: float32
device: cpu
steps: 28
guidance: 4.0
timestep_spacing: trailing
input_fill: null
