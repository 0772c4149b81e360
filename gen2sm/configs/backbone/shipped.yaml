# The model gen2sm ships: its own small Zero123-style model (pixel space, 32 px, ray maps + camera FiLM, ~10 M
# parameters), trained on procedural renders and shipped in the package: runs on any CPU.
# path: null = the shipped weights (gen2sm/assets/shipped); or a folder written by `gen2sm train`.
# Model card: gen2sm/assets/shipped/README.md. Run by gen2sm.backbones.pixel.PixelBackbone.
_target_: gen2sm.backbones.shipped.load_shipped
path: null
dtype: float32
device: cpu
