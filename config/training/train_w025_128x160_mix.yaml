# Phase 2 of the shipped default weights: the same model, resumed from phase 1
# (config/training/train_w025_128x160.yaml) with synthetic sequences and JPEG augmentation
# added to the mix, for scenes other than the 7-Scenes kitchen. Planes stay those
# of phase 1 (they are part of the checkpoint). Run after phase 1 with:
#   maskmvs train run --config config/training/train_w025_128x160_mix.yaml --run-dir ~/.cache/maskmvs/w025 --resume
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
masknet_steps: 1369
dispnet_steps: 2000
joint_steps: 0    # a 390-step joint fine-tune at lr 2e-5 did not help (val 0.107 -> 0.122)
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
