# Session 4, issue 12: depth that holds on unseen scenes. From the shipped weights, with
# every lever at once (compute allowed one run): the re-registered 7-Scenes frames 0-759,
# photo-textured synthetic scenes (BSDS500 + Urban100; Kodak24 held out for evaluation),
# scene scale 0.25-2 (near-range scenes down to ~0.1 m), a random plane set per tuple
# (far/near 4-30, centred on its median: DispNet learns to read depth relative to the
# planes, as planes: adaptive and user plane ranges need), bf16:
#   maskmvs train run --config experiments/train_w025_ft9_photo_planes.yaml --run-dir ~/.cache/maskmvs/ft9 \
#     --init-weights maskmvs_ros/weights/maskmvs_w025.safetensors
model:
  masknet_width: 0.25
  dispnet_width: 0.25
  height: 128
  width: 160
  min_depth_m: 0.05
  max_depth_m: 100.0
planes: inverse          # with --init-weights the weights' planes are kept (the reference planes)
plane_min_depth_m: 0.5
plane_max_depth_m: 10.0
plane_ratio_range: [4.0, 30.0]
batch_size: 4
neighbours: 2
masknet_steps: 1500
dispnet_steps: 1000
joint_steps: 0
dispnet_during_masknet: true
lr_masknet: 5.0e-5
lr_dispnet: 4.0e-5
lr_schedule: cosine
lr_min_ratio: 0.05
flip: 0.5
scale_range: [0.25, 2.0]
checkpoint_every: 25
eval_every: 250
log_every: 10
val_tuples: 64
threads: 2
precision: bf16
data:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "0:760"
    weight: 0.35
    scale_range: [0.6, 1.6]
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 7000
    trajectories: [handheld, orbit, sideways]
    low_texture_fraction: 0.2
    motion_blur: 0.2
    texture_photos: [../shared/data/textures/bsds500, ../shared/data/textures/urban100]
    photo_fraction: 0.8
    weight: 0.25
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 8000
    trajectories: [orbit, handheld, forward]
    low_texture_fraction: 0.3
    motion_blur: 0.3
    texture_photos: [../shared/data/textures/bsds500, ../shared/data/textures/urban100]
    photo_fraction: 0.6
    weight: 0.2
  - kind: synthetic
    sequences: 48
    frames_per_sequence: 30
    profile: indoor
    seed: 3000
    trajectories: [orbit, orbit, handheld]
    low_texture_fraction: 0.5
    motion_blur: 0.3
    weight: 0.2
val:
  - kind: 7scenes
    path: ../shared/data/7scenes-redkitchen
    frames: "760:800"
