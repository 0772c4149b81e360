# rembg (gen2sm.masks.RembgMasker): a learned background remover through the rembg package
# (pip install rembg; not a gen2sm dependency), from its .onnx model file on this machine:
# masker.model_path=FILE (e.g. u2net.onnx; the file's stem is rembg's model name). Nothing is downloaded.
_target_: gen2sm.masks.RembgMasker
model_path: null       # masker.model_path=FILE, needed
threshold: 0.5         # the network's soft mask is thresholded here (0..1)
