# Session 9, issue 12: stage 2 alone for longer, with photo textures. Run 29's stage-2-only fine-tune (DispNet
# on the frozen shipped MaskNet, 3e-5) on run 11's mix (photo textures on two synthetic sources; run 11 gave the
# best held-out synthetic rooms of session 5), 3000 steps, seed 32, bf16. Started at the end of session 9.
#   maskmvs train run --config experiments/train_w025_ft32_dispnet_only_photos.yaml --run-dir ~/.cache/maskmvs/ft32 \
#     --init-weights maskmvs_ros/weights/maskmvs_w025.safetensors
model:
  masknet_width: 0.25
  dispnet_width: 0.25
  height: 128
  width: 160
  min_depth_m: 0.1
  max_depth_m: 100.0
planes: histogram        # with --init-weights the weights' planes are kept
theta_min: 0.02
theta_max: 1.0
batch_size: 4
neighbours: 2
masknet_steps: 0
dispnet_steps: 3000
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 5.0e-6
lr_dispnet: 3.0e-5
lr_schedule: cosine
lr_min_ratio: 0.05
flip: 0.5
scale_range: [0.6, 1.6]
checkpoint_every: 25
eval_every: 500
log_every: 10
val_tuples: 64
threads: 1
precision: bf16
seed: 32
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
    texture_photos: [../shared/data/textures/bsds500, ../shared/data/textures/urban100]
    photo_fraction: 0.8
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
    texture_photos: [../shared/data/textures/bsds500, ../shared/data/textures/urban100]
    photo_fraction: 0.6
    weight: 0.2
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
