# A randomly initialised Zero123 with every interface shape of the real model (~0.5 M parameters):
# exercises the real code path on a CPU in seconds. Its poses are meaningless.
_target_: gen2sm.backbones.zero123.Zero123Backbone.random
size: tiny
seed: 0
flavor: zero123
dtype: float32
device: cpu
