# Stable Zero123 (stable_zero123.ckpt; licence sai-nc-community: non-commercial use only), from a local diffusers-format folder.
# Get it: convert the original checkpoint with `gen2sm convert CKPT ${weights_dir}/stable-zero123`, or download a
# diffusers-format copy (e.g. huggingface-cli download kxic/stable-zero123 --local-dir DIR) and pass backbone.path=DIR.
_target_: gen2sm.backbones.zero123.Zero123Backbone.from_pretrained
path: ${weights_dir}/stable-zero123
flavor: stable_zero123
dtype: float32          # the official code runs fp32; bf16 halves memory and time on recent GPUs
device: auto            # cuda when available
variant: null           # e.g. fp16, fp16_ema for repositories that ship variants
max_rows: null          # rows per UNet call inside predict_noise (null: the score's chunk_rows)
gradient_checkpointing: false
