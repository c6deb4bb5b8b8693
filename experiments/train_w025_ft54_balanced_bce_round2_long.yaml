# Session 11, issue 12: run 52 (the lineage's last recipe from the session-11 weights) four times as long,
# 2400 MaskNet + 1600 DispNet steps, seed 54: does a longer fine-tune make a better average with the weights it
# starts from? (Alone, the longer balanced runs 43-44 were no better than the 600 + 400 ones.)
#   maskmvs train run --config experiments/train_w025_ft54_balanced_bce_round2_long.yaml --run-dir ~/.cache/maskmvs/ft54 \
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
masknet_steps: 2400
dispnet_steps: 1600
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 5.0e-5
lr_dispnet: 3.0e-5
lr_schedule: cosine
lr_min_ratio: 0.05
flip: 0.5
scale_range: [0.6, 1.6]
checkpoint_every: 50
eval_every: 500
log_every: 10
val_tuples: 64
threads: 1
precision: bf16
masknet_loss: balanced_bce
seed: 54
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
