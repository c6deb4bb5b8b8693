# Run 94 (session 21, issue 12): run 88's recipe (log planes, room_scale 1.4) for 1200 more stage-1 steps from the
# mean of runs 92 and 93 (each the mean of its snapshots at steps 100-1500), which read 7-Scenes 0.1049 and TUM
# 0.1375 (better than the session-20 weights) but the held-out mean 0.120 (near handheld 0.130). Seed 94.
#   maskmvs train run --config experiments/train_w025_ft94_log_planes_fourth.yaml --run-dir ~/.cache/maskmvs/ft94 --init-weights <mean of runs 92 and 93>
model:
  masknet_width: 0.25
  dispnet_width: 0.25
  height: 128
  width: 160
  min_depth_m: 0.1
  max_depth_m: 100.0
planes: log              # 16 planes uniform in log depth over 0.5-10 m (re-planed: --planes-from-config)
plane_min_depth_m: 0.5
plane_max_depth_m: 10.0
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
seed: 94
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
    room_scale: 1.4
    seed: 1000
    weight: 0.15
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    room_scale: 1.4
    seed: 3000
    trajectories: [orbit, orbit, handheld]
    low_texture_fraction: 0.5
    motion_blur: 0.3
    weight: 0.2
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    room_scale: 1.4
    seed: 5000
    trajectories: [orbit, handheld]
    low_texture_fraction: 0.4
    motion_blur: 0.3
    weight: 0.2
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
