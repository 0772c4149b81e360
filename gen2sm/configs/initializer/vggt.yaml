# VGGT (gen2sm.initializers.VGGTInitializer): a feed-forward camera model, installed from its repository
# (not on the package registry: pip install git+https://github.com/facebookresearch/vggt) with its weights
# in a local file; nothing is downloaded.
_target_: gen2sm.initializers.VGGTInitializer
weights: ???           # initializer.weights=FILE (model.pt or .safetensors of the VGGT state dict)
device: cpu
dtype: float32         # bfloat16 on a GPU that has it
image_size: 518
confidence: 0.5        # VGGT gives no confidence in the relative pose: the proposal's
