# Run 80 (session 19, issue 12): a seed control of run 78: its recipe (metric_baselines and a fifth source of
# synthetic rooms scaled by 1.3-2.2, from the session-18 shipped weights) with seed 80.
#   maskmvs train run --config experiments/train_w025_ft80_metric_baselines_far_source_seed80.yaml --run-dir ~/.cache/maskmvs/ft80 \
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
masknet_steps: 1200
dispnet_steps: 0
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 1.0e-4
lr_dispnet: 6.0e-5
lr_schedule: constant
flip: 0.5
scale_range: [0.6, 1.6]
metric_baselines: true
checkpoint_every: 100
snapshot_every: 100
eval_every: 500
log_every: 10
val_tuples: 64
threads: 1
precision: bf16
masknet_loss: balanced_bce
dispnet_grad_weight: 0.0
seed: 80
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
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 7000
    scale_range: [1.3, 2.2]
    trajectories: [handheld, orbit, sideways]
    low_texture_fraction: 0.3
    weight: 0.15
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
