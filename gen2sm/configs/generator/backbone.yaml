# The intermediate views the paper's method uses: the scoring backbone's own generations at the N
# Fibonacci-hemisphere viewpoints (layout: fibonacci), with the official sampler settings.
# layout: zero123plus_v1.1 / zero123plus_v1.2 / sv3d_orbit generates the same model's views at those
# models' viewpoints instead (to compare view sets apart from who draws them).
_target_: gen2sm.generators.BackboneGenerator
n_views: ${n_views}
band: [0.0, 90.0]        # elevations of the Fibonacci viewpoints (official: upper hemisphere); [-90, 90] for views from below
layout: fibonacci
reference_input: generation   # the image generated from: the official 220-px thumbnail, or score (the query's framing)
seed: ${seed}
generation:
  steps: 50
  guidance: 3.0
  eta: 1.0
  batch_size: 32
