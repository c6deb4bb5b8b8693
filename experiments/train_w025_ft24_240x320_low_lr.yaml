# Session 7 (started at its end, not evaluated in it), issue 12: run 22's 240x320 profile, continued from its
# step-1200 weights at a fifth of its learning rates (1e-5 / 6e-6), 1400 + 1000 steps, bf16, one thread.
# Run 22 left both dev sets 5-9% too near at 240x320; run 21 showed that a low rate keeps TUM's scale.
#   maskmvs train export --run-dir ~/.cache/maskmvs/ft22 --out ~/.cache/maskmvs/ft22/ft22_step1200.safetensors
#   maskmvs train run --config experiments/train_w025_ft24_240x320_low_lr.yaml --run-dir ~/.cache/maskmvs/ft24 \
#     --init-weights ~/.cache/maskmvs/ft22/ft22_step1200.safetensors
model:
  masknet_width: 0.25
  dispnet_width: 0.25
  height: 240
  width: 320
  min_depth_m: 0.1
  max_depth_m: 100.0
planes: histogram        # with --init-weights the weights' planes are kept
theta_min: 0.02
theta_max: 1.0
batch_size: 4
neighbours: 2
masknet_steps: 1400
dispnet_steps: 1000
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 1.0e-5
lr_dispnet: 6.0e-6
lr_schedule: cosine
lr_min_ratio: 0.05
flip: 0.5
scale_range: [0.6, 1.6]
checkpoint_every: 20
eval_every: 200
log_every: 10
val_tuples: 64
threads: 1
precision: bf16
data:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "0:760"
    weight: 0.45
    scale_range: [1.0, 1.0]
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 1000
    weight: 0.15
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 3000
    trajectories: [orbit, orbit, handheld]
    low_texture_fraction: 0.5
    motion_blur: 0.3
    weight: 0.2
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 5000
    trajectories: [orbit, handheld]
    low_texture_fraction: 0.4
    motion_blur: 0.3
    weight: 0.2
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
