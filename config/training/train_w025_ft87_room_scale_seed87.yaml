# The shipped lineage, step 11 of docs/training.md (session 20, issue 12), one of its four runs: run 87 is run 73 (the step-10
# recipe with metric_baselines, from the session-18 shipped weights) with `room_scale: 1.4` on its three synthetic sources: the walls' distance beyond the camera's region
# times 1.4, the objects where they were (pixels beyond 4 m: 22% instead of 3% on generator seeds 1000-1007),
# against runs 74 and 77, whose scaled rooms also moved and enlarged the objects. Seed 87: a fourth seed of run 83's recipe, for a soup of its four runs.
#   maskmvs train run --config config/training/train_w025_ft87_room_scale_seed87.yaml --run-dir ~/.cache/maskmvs/ft87 --init-weights <the session-18 weights: git show c480662:maskmvs_ros/weights/maskmvs_w025.safetensors>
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
seed: 87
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
