# Session 7, issue 12: does a fine-tune move TUM's scale because of the data, or because a fresh Adam at
# 5e-5 kicks the weights out of their basin? Run 14's control recipe (the shipped lineage's data mix) at a
# tenth of its learning rates (5e-6 / 3e-6), 900 + 600 steps, bf16, one thread. First run trained with the
# session-7 warp (OpenCV, zero padding: a sample less than a pixel outside the image blends its edge with
# zero instead of being clamped), which is also what inference now uses.
#   maskmvs train run --config experiments/train_w025_ft21_low_lr.yaml --run-dir ~/.cache/maskmvs/ft21 \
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
masknet_steps: 900
dispnet_steps: 600
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 5.0e-6
lr_dispnet: 3.0e-6
lr_schedule: cosine
lr_min_ratio: 0.05
flip: 0.5
scale_range: [0.6, 1.6]
checkpoint_every: 25
eval_every: 250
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
