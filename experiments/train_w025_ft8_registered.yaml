# Session 4: fine-tune the shipped weights on the re-registered 7-Scenes frames
# (depth on the colour grid, colour K 521.95: now consistent with the colour
# parallax, so scale augmentation applies to every source) plus the synthetic mix:
#   maskmvs train run --config experiments/train_w025_ft8_registered.yaml --run-dir ~/.cache/maskmvs/ft8 \
#     --init-weights maskmvs_ros/weights/maskmvs_w025.safetensors
model:
  masknet_width: 0.25
  dispnet_width: 0.25
  height: 128
  width: 160
  min_depth_m: 0.1
  max_depth_m: 100.0
planes: inverse          # with --init-weights the weights' planes are kept
plane_min_depth_m: 0.5
plane_max_depth_m: 10.0
batch_size: 4
neighbours: 2
masknet_steps: 3000
dispnet_steps: 1500
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 5.0e-5
lr_dispnet: 3.0e-5
lr_schedule: cosine
lr_min_ratio: 0.05
flip: 0.5
scale_range: [0.6, 1.6]
checkpoint_every: 50
eval_every: 250
log_every: 10
val_tuples: 64
threads: 2
precision: bf16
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
