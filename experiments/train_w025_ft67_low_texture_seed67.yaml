# Session 17, issue 12: run 65 (the shipped lineage's step-9 recipe from the shipped weights) with seed 67, 1000
# stage-1 steps, and low-texture walls and objects in 60% of the synthetic draws (0.2 / 0.5 / 0.4 before): TUM's
# far floor (2-4 m, 24% of its GT pixels, read at 0.70 of its depth) and the demo's far walls are bare, so only
# context can place them; does more bare training surface teach DispNet to continue the textured geometry?
#   maskmvs train run --config experiments/train_w025_ft67_low_texture_seed67.yaml --run-dir ~/.cache/maskmvs/ft67 \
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
masknet_steps: 1000
dispnet_steps: 800
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 1.0e-4
lr_dispnet: 6.0e-5
lr_schedule: constant
flip: 0.5
scale_range: [0.6, 1.6]
checkpoint_every: 100
snapshot_every: 100
eval_every: 500
log_every: 10
val_tuples: 64
threads: 1
precision: fp32
masknet_loss: balanced_bce
dispnet_grad_weight: 0.0
seed: 67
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
    low_texture_fraction: 0.6
    seed: 1000
    weight: 0.15
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    low_texture_fraction: 0.6
    seed: 3000
    trajectories: [orbit, orbit, handheld]
    motion_blur: 0.3
    weight: 0.2
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    low_texture_fraction: 0.6
    seed: 5000
    trajectories: [orbit, handheld]
    motion_blur: 0.3
    weight: 0.2
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
