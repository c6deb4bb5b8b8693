# Session 8, issue 12: run 24 continued (does more low-rate training at 240x320 keep improving?), from its
# final weights at the same rates (1e-5 / 6e-6), 900 + 600 steps, bf16, one thread. Run 24 at 240x320 gave
# 0.128 (0.935) / 0.210 (0.987), against run 22's 0.132 (0.915) / 0.223 (0.947).
#   maskmvs train export --run-dir ~/.cache/maskmvs/ft24 --out ~/.cache/maskmvs/ft24/ft24_final.safetensors
#   maskmvs train run --config experiments/train_w025_ft25_240x320_continued.yaml --run-dir ~/.cache/maskmvs/ft25 \
#     --init-weights ~/.cache/maskmvs/ft24/ft24_final.safetensors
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
