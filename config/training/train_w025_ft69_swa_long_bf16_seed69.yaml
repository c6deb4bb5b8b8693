# The shipped lineage, step 10 of docs/training.md (session 18, issue 12): run 69, run 65's recipe (the lineage's
# step 9: constant rates 1e-4 / 6e-5, balanced BCE, float32 snapshots every 100 steps) from the session-17 shipped
# weights, seed 69, bf16 autocast with channels_last on an AVX512-BF16 machine (0.93 s a step on one core, against
# 2.7 s in fp32 on the AVX2 machine of sessions 13-17), 2400 stage-1 steps and no stage 2. The shipped weights are
# the mean of the session-17 weights and the mean of the first 12 snapshots (steps 100-1200; at constant rates a
# 1200-step run should write the same 12 snapshots, not checked):
#   maskmvs train run --config config/training/train_w025_ft69_swa_long_bf16_seed69.yaml --run-dir ~/.cache/maskmvs/ft69 \
#     --init-weights <the session-17 weights: git show 6727ea9:maskmvs_ros/weights/maskmvs_w025.safetensors>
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
dispnet_steps: 0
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
precision: bf16
masknet_loss: balanced_bce
dispnet_grad_weight: 0.0
seed: 69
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
