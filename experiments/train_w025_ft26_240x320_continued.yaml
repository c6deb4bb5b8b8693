# Session 8 (started at its end), issue 12: run 25 continued from its final weights, same recipe and rates
# (1e-5 / 6e-6), 900 + 600 steps, bf16, one thread: run 25's 7-Scenes 760-799 validation went 0.151 (step
# 200) -> 0.148 (1500), run 24's ended at 0.157.
#   maskmvs train export --run-dir ~/.cache/maskmvs/ft25 --out ~/.cache/maskmvs/ft25/ft25_final.safetensors
#   maskmvs train run --config experiments/train_w025_ft26_240x320_continued.yaml --run-dir ~/.cache/maskmvs/ft26 \
#     --init-weights ~/.cache/maskmvs/ft25/ft25_final.safetensors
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
masknet_steps: 900
dispnet_steps: 600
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
