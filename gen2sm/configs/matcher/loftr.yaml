# LoFTR (gen2sm.matching.LoFTRMatcher, kornia) from a local weights file: weights=FILE
# (elevation.matcher_weights=FILE; initializer.matcher_options.weights=FILE). Nothing is downloaded.
_target_: gen2sm.matching.LoFTRMatcher
weights: null          # the weights file, needed
variant: indoor_new    # which published model the file is: outdoor, indoor or indoor_new (One-2-3-45's indoor_ds_new.ckpt)
size: 480              # both images matched as size x size grayscale (a multiple of 8; One-2-3-45: 480)
threshold: 0.0         # minimum match confidence
device: cpu
