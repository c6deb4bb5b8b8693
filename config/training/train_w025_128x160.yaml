# Training config of the shipped default weights (maskmvs_ros/weights/maskmvs_w025.safetensors).
# Chosen for 2 CPU cores: width 0.25 for both networks, 128x160 px, D = 16,
# two neighbours per reference. Run with:
#   maskmvs train run --config config/training/train_w025_128x160.yaml --run-dir ~/.cache/maskmvs/w025
# (the shipped weights stopped this phase early and continued with config/training/train_w025_128x160_mix.yaml).
model:
  masknet_width: 0.25
  dispnet_width: 0.25
  height: 128
  width: 160
  min_depth_m: 0.1
  max_depth_m: 100.0
planes: histogram        # computed from the training depths at start (200 bins)
theta_min: 0.02
theta_max: 1.0
batch_size: 4
neighbours: 2
masknet_steps: 3000
dispnet_steps: 1000
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 2.0e-4
lr_dispnet: 1.0e-4
checkpoint_every: 50
eval_every: 200
log_every: 10
val_tuples: 16
threads: 2
data:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "0:760"
    weight: 1.0
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
