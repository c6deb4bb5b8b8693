# Session-3 round: continue the shipped weights (config/training/train_w025_ft2_orbit.yaml)
# with scene-scale augmentation (scale_range: each tuple's depths and camera
# positions scaled by one factor, so metric depth must come from parallax: the
# session-2 weights read TUM cabinet 11% too deep and 7-Scenes 6% too shallow),
# a longer MaskNet stage, fresh synthetic orbit scenes (seed 5000) and a cosine
# learning-rate decay in each stage (plain repeats at a constant rate had
# stopped paying: ft3 = ft2 within noise). Fresh optimisers:
#   maskmvs train run --config config/training/train_w025_ft4_scale.yaml --run-dir ~/.cache/maskmvs/ft4 \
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
masknet_steps: 3000
dispnet_steps: 1500
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 1.0e-4
lr_dispnet: 5.0e-5
lr_schedule: cosine
lr_min_ratio: 0.05
flip: 0.5
scale_range: [0.6, 1.6]
checkpoint_every: 50
eval_every: 500
log_every: 10
val_tuples: 64
threads: 2
data:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "0:760"
    weight: 0.45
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
