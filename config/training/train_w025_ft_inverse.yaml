# Inverse-depth arm of the plane
# ablation (docs/training.md, "Plane sets"). Same model, data mix and steps as
# experiments/train_w025_ft_hist.yaml; only the planes differ. Starts from the shipped
# weights with fresh optimisers and re-planes them (--planes-from-config):
#   maskmvs train run --config config/training/train_w025_ft_inverse.yaml --run-dir ~/.cache/maskmvs/ft_inverse \
#     --init-weights maskmvs_ros/weights/maskmvs_w025.safetensors --planes-from-config
# Later sessions continue it with --resume on the same run dir.
model:
  masknet_width: 0.25
  dispnet_width: 0.25
  height: 128
  width: 160
  min_depth_m: 0.1
  max_depth_m: 100.0
planes: inverse          # 16 planes uniform in 1/depth over 0.5-10 m (the planesweep default)
plane_min_depth_m: 0.5
plane_max_depth_m: 10.0
theta_min: 0.02
theta_max: 1.0
batch_size: 4
neighbours: 2
masknet_steps: 1000
dispnet_steps: 600
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 1.0e-4
lr_dispnet: 5.0e-5
flip: 0.5
checkpoint_every: 50
eval_every: 200
log_every: 10
val_tuples: 16
threads: 1
data:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "0:760"
    weight: 0.6
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 1000
    weight: 0.4
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
