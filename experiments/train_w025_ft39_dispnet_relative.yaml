# Session 10, issue 12: run 29 (DispNet alone on the frozen shipped MaskNet, 3e-5, 1000 steps, bf16) with
# `dispnet_loss: relative_l1`: each pixel's inverse-depth error divided by its GT inverse depth, so far pixels
# count as much as near ones. Every replay reads far depth too shallow and near depth too deep (TUM 2-4 m
# at scale 0.71, 4-8 m at 0.56; 0.5-1 m at 1.14), and the paper's inverse-depth L1 weights a far pixel's
# error down by 1 / depth. Control: runs 29-31 (the same recipe with the inverse L1, seeds 0, 30, 31).
#   maskmvs train run --config experiments/train_w025_ft39_dispnet_relative.yaml --run-dir ~/.cache/maskmvs/ft39 \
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
dispnet_steps: 1000
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 5.0e-6
lr_dispnet: 3.0e-5
lr_schedule: cosine
lr_min_ratio: 0.05
flip: 0.5
scale_range: [0.6, 1.6]
checkpoint_every: 25
eval_every: 200
log_every: 10
val_tuples: 64
threads: 1
precision: bf16
dispnet_loss: relative_l1   # the only change from run 29 (same seed: the same tuples in the same order)
seed: 29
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
