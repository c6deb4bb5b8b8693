# Session-2 round 2: continue the better arm of the plane ablation
# (experiments/train_w025_ft_hist.yaml / config/training/train_w025_ft_inverse.yaml) with object-scan data
# added: synthetic orbits that look down at low-texture floors and objects, with
# motion blur. Starts from that arm's exported weights with fresh optimisers:
#   maskmvs train run --config config/training/train_w025_ft2_orbit.yaml --run-dir ~/.cache/maskmvs/ft2 \
#     --init-weights ~/.cache/maskmvs/ft_hist/ft_hist.safetensors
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
masknet_steps: 1500
dispnet_steps: 1000
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 1.0e-4
lr_dispnet: 5.0e-5
flip: 0.5
checkpoint_every: 50
eval_every: 250
log_every: 10
val_tuples: 64        # run 4 logged 16 (too few to select on); validation does not change training
threads: 2
data:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "0:760"
    weight: 0.5
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 1000
    weight: 0.2
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 3000
    trajectories: [orbit, orbit, handheld]
    low_texture_fraction: 0.5
    motion_blur: 0.3
    weight: 0.3
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
