# gen2sm's small Zero123-style model (gen2sm/backbones/shipped.py), trained with a curriculum.
#   gen2sm train shipped_warp [KEY=VALUE ...]
# Re-running the same command resumes from RUN_DIR/checkpoints/last.ckpt.
seed: 0
threads: 2                     # torch threads (the CPU machines have 2 cores)
run_dir: runs/shipped_warp     # checkpoints, logs, diagnostics, sample grids, the latest export
output: runs/shipped_warp/export   # the final export (fp16 safetensors, gen2sm.json, training.png); a checkout ships it by copying it to gen2sm/assets/shipped
init_from: null                # optional model folder to warm-start from (e.g. a run without the warp pathway)
pathways: [camera_rays, camera_warp, camera_film]   # camera_splat also needs depth_net (the recipe 'shipped')
depth_net: null                # the DepthNet folder a camera_splat model starts from (gen2sm train-depth)

data:
  cache: runs/banks            # rendered view banks (safetensors), reused across runs
  generation_framing: 0.3      # share of conditions in the 220/256 generation framing
  near_fraction: 0.7           # share of pairs whose cameras are at most near_angle apart (learnable first)
  near_angle: 50.0
  core:            {first_seed: 0,      objects: 20,  views: 200, seed: 0}   # stage 1: overfit these
  core_heldout:    {first_seed: 0,      objects: 20,  views: 8,   seed: 7}   # unseen views of the core objects
  wide:            {first_seed: 20,     objects: 600, views: 16,  seed: 1}   # stage 2: widen to these
  heldout_objects: {first_seed: 100000, objects: 40,  views: 8,   seed: 9}   # never trained on

model: {}                      # overrides of SHIPPED_UNET_CONFIG (changing it changes the shipped architecture)

optim:
  batch_size: 64
  lr: 3.0e-4
  warmup_steps: 200
  depth_lr: 1.0e-4             # the depth network of a camera_splat model, trained end to end (0: frozen)
  weight_decay: 0.0
  ema_decay: 0.999

diffusion:
  p_uncond: 0.1                # classifier-free-guidance dropout
  t_focus: [300, 500]          # the score works at t = 400..422
  focus_fraction: 0.5

curriculum:
  start_stage: 1               # 2 skips the core-objects stage (a warm-started model)
  target_gap: 0.10             # pose-sensitivity gap at t=400 on unseen views of the core objects
  stage1_min_steps: 500
  stage1_max_steps: 1500
  core_share: 0.3              # share of stage-2 draws from the core objects
  diagnose_every: 250
  diagnose_pairs: 48
  near_angle: 60.0             # the core_near diagnostic: held-out pairs at most this far apart
  timesteps: [250, 400, 600]   # the final diagnosis of the export uses gen2sm diagnose (all five)

trainer:
  accelerator: cpu
  precision: bf16-mixed
  max_steps: 6000
  max_time: "00:01:30:00"      # DD:HH:MM:SS
  log_every_n_steps: 10
  checkpoint_every: 100
  progress_bar: false
