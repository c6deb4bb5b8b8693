# Parameters of maskmvs_node (also read by `maskmvs replay --params` and `maskmvs demo`).
# Standard ROS 2 layout; pass with: --ros-args --params-file config/maskmvs.yaml
# `/**:` applies to the node under any name and namespace (launch/maskmvs.launch.py).
# Every parameter is documented in maskmvs_ros/stream/params.py (type, range, live-changeable).
/**:
  ros__parameters:
    # depth method: maskmvs (networks) or planesweep (classical, no weights)
    method: "maskmvs"
    # safetensors weights path; empty = the shipped default
    weights: ""
    # auto | cpu | cuda | cuda:N (auto picks CUDA when available)
    device: "auto"
    # network input height in px (0 = the weights' / 240 for planesweep)
    network_height: 0
    # network input width in px (0 = the weights' / 320 for planesweep)
    network_width: 0
    # planes swept: auto (the weights' / inverse), inverse, log, adaptive, paper or a planes YAML path
    planes: "auto"
    # nearest plane for 'inverse', 'log' and 'adaptive' (start), m; e.g. 0.2 for a manipulation bin
    plane_min_depth_m: 0.5
    # farthest plane for 'inverse', 'log' and 'adaptive' (start), m; e.g. 1.5 for a manipulation bin
    plane_max_depth_m: 10.0
    # planesweep number of planes (maskmvs uses its weights')
    num_planes: 16
    # planesweep photometric cost
    planesweep_cost: "zncc"
    # planesweep cost window, px (odd)
    planesweep_window: 7
    # CPU threads for inference (0 = torch default, the core count)
    threads: 0
    # neighbours: each neighbour's warp + MaskNet pass is a single-threaded task on a pool of 'threads'
    # (output bytes independent of the thread count, robust on a loaded CPU); ops: torch's multi-threaded
    # ops on one batched pass; auto: neighbours for maskmvs on a CPU, else ops
    thread_mode: "auto"
    # network precision: auto (bf16 on a CPU with AMX / AVX512-BF16, fp16 on CUDA, else fp32), fp32, bf16 or fp16 (CUDA only)
    precision: "auto"
    # torch.compile the networks for the fixed network size (CUDA: with CUDA graphs); the first frames compile
    compile: false
    # photometric scale fit: each depth map is multiplied by the factor (per frame, then per cell), searched
    # within 1/scale_fit..scale_fit, that best explains the neighbours' pixels; 0 = off
    scale_fit: 1.6
    # the scale fit's grid of cells (rows): each cell's own factor moves the frame's there by the cell's
    # evidence, a smooth factor map; rows = cols = 1: one factor per frame
    scale_fit_rows: 6
    # the scale fit's grid of cells (columns); see scale_fit_rows
    scale_fit_cols: 8
    # the evidence (scored pixels, each weighted by the cell's gain over scale_fit_gain_ref) at which a cell's
    # own scale counts half against the frame's (more: smoother)
    scale_fit_prior_px: 50.0
    # the relative drop of a cell's error from the frame's factor to the cell's own minimum at which its scored
    # pixels count at face value in its evidence (a deeper drop counts more, a shallower one less); 0 = every
    # pixel counts 1; else 0.001-1
    scale_fit_gain_ref: 0.1
    # the scale fit's local normalisation window, px at network size (odd): its photometric error ignores
    # exposure, gain and vignetting changes between views; 0 = off, else odd, 3-63
    scale_fit_window: 9
    # the least local contrast of that normalisation, in per-image standard deviations
    scale_fit_contrast_floor: 0.03
    # the least relative drop of the scale fit's error from factor 1 that counts as a fit (frame and cells)
    scale_fit_min_gain: 0.04
    # also estimate the left-right mirrored views (K and poses mirrored) and average the two depth maps:
    # about twice the network time, a few percent lower error
    test_time_flip: false
    # neighbour keyframes per reference frame
    num_neighbours: 2
    # temporal fusion: each estimate is averaged (inverse depth) with those of the last N frames that agree
    # with it after reprojection into the new camera (static scene); 0 = off
    fusion_frames: 8
    # temporal fusion: largest relative inverse-depth difference of a reprojected earlier estimate that is
    # averaged in
    fusion_tolerance: 0.3
    # depth below this confidence is published as NaN (0..1) [live]
    min_confidence: 0.0
    # published depth size: paired (camera size / an integer, nearest the network size: what
    # RTAB-Map and depth_image_proc accept), network, or camera (nearest resampling)
    output_resolution: "paired"
    # also publish sensor_msgs/PointCloud2 XYZ in the optical frame on 'depth/points'
    publish_points: false
    # camera poses from the 'pose' topic or from /tf (world_frame to the image frame_id;
    # camera_extrinsic and pose_is_body_frame apply to the topic only)
    pose_source: "topic"
    # pose_source tf: the fixed frame camera poses are looked up in
    world_frame: "map"
    # raw: subscribe 'image' (sensor_msgs/Image); compressed: 'image/compressed' (JPEG or PNG)
    image_transport: "raw"
    # type of the 'pose' topic
    pose_type: "pose_stamped"
    # pose child frame uses the ROS body convention (x forward, z up)
    pose_is_body_frame: false
    # static camera optical frame in the pose child frame: x y z qx qy qz qw (m)
    camera_extrinsic: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    # QoS of image/camera_info/pose subscriptions (sensor_data for best-effort publishers)
    input_qos: "reliable"
    # QoS of depth/confidence/points publishers
    output_qos: "reliable"
    # longest wait of an image for a pose at or after its stamp (and its camera_info), s;
    # covers SLAM latency (wall time live, bag time in replay)
    pose_wait_s: 0.5
    # largest image-to-pose time offset used for association, s
    max_pose_dt_s: 0.05
    # faster camera translation is a tracking jump, m/s
    max_speed_m_s: 5.0
    # faster camera rotation is a tracking jump, deg/s
    max_angular_speed_deg_s: 360.0
    # keyframes kept
    max_keyframes: 30
    # pose distance from the last keyframe that makes a new one [live]
    keyframe_min_distance: 0.1
    # preferred neighbour baseline, m [live]
    optimal_baseline_m: 0.15
    # shortest neighbour baseline, m (shorter baselines give unreliable depth) [live]
    min_baseline_m: 0.08
    # longest neighbour baseline, m [live]
    max_baseline_m: 0.5
    # > 0: the *_baseline_m limits and keyframe_min_distance hold at this median scene depth and scale with the
    # last estimate's median depth (bins and rooms with one setting), m; 0 = metric [live]
    baseline_depth_m: 0.0
    # largest neighbour rotation, deg [live]
    max_rotation_deg: 30.0
    # oldest usable keyframe, s [live]
    max_age_s: 20.0
    # a longer pause between frames resets the keyframes, s
    max_gap_s: 1.0
    # larger images / camera_infos are refused before allocating, px
    max_image_pixels: 16777216
    # period of /diagnostics, s
    diagnostics_period_s: 1.0
