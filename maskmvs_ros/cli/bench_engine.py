"""End-to-end benchmark: encoded Image message in, depth message out, against a same-run baseline.

Every frame goes through the node's own code, in-process: the
:class:`~maskmvs_ros.msgs.frames.FrameDecoder` (pose and image messages), the
:class:`~maskmvs_ros.stream.pipeline.DepthPipeline` (pose association, resize,
keyframes, estimator) and the output message builders. The frames are a
rendered synthetic sequence (:mod:`maskmvs_ros.data.synthetic`) at camera size.

The baseline runs the same frames, interleaved frame by frame with the
configuration under test so that load changes hit both alike: today's
path before issue 13, i.e. fp32 eager networks with BatchNorm, MaskNet
padding to 64, and the float64 per-pixel warp kept here (:func:`legacy_warp_to_planes`)
for this comparison only. The stage breakdown times the estimator's own
stages (upload, warp, MaskNet, DispNet) and the pipeline's temporal fusion on
the last frame's inputs; the
roofline compares the networks' achieved GFLOP/s with dense fp32 and bf16
matmul peaks measured in the same process.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, cast

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from maskmvs_ros.core.estimator import DepthEstimator, DepthResult
from maskmvs_ros.core.estimator_config import ModelConfig
from maskmvs_ros.core.images import SourceImages
from maskmvs_ros.core.methods import MaskMVSMethod
from maskmvs_ros.core.model import MaskMVSModel
from maskmvs_ros.core.precision import Precision
from maskmvs_ros.core.scale_fit import photometric_scale_map
from maskmvs_ros.data.synthetic.render import render_views
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, sequence_setup
from maskmvs_ros.data.synthetic.trajectories import TrajectoryKind
from maskmvs_ros.stream.params import NodeParams
from maskmvs_ros.stream.pipeline import DepthPipeline, Drop, Job

__all__ = [
    "FrameMessages",
    "RunTimes",
    "ProfileResult",
    "time_call",
    "matmul_peak_gflops",
    "synthetic_messages",
    "baseline_estimator",
    "legacy_warp_to_planes",
    "bench_profile",
    "bench_messages",
]

_STAMP_STEP_NS = 100_000_000
"""Message stamps are 0.1 s apart (a 10 Hz keyframe stream), whatever the render spacing."""


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_call(fn: Callable[[], object], device: torch.device, repeats: int = 5, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` in seconds after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def matmul_peak_gflops(
    device: torch.device, dtype: torch.dtype = torch.float32, n: int = 2048, repeats: int = 5
) -> float:
    """Achieved GFLOP/s of a dense ``n x n`` matmul in ``dtype`` on ``device``."""
    a = torch.randn(n, n, device=device).to(dtype)
    b = torch.randn(n, n, device=device).to(dtype)
    t = time_call(lambda: a @ b, device, repeats=repeats)
    return 2.0 * n**3 / t / 1e9


def legacy_warp_to_planes(
    src: SourceImages,
    K_b33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    depths_d: torch.Tensor,
    K_src_bn33: torch.Tensor | None = None,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The warp before issue 13, for the baseline only: float64, per pixel and plane, masked afterwards.

    It reads the normalised images; arguments as for :func:`warp_images_to_planes` (the baseline's fp32
    networks take float32).
    """
    src_bnchw = src.normalised_bn3hw
    B, N, C, H, W = src_bnchw.shape
    D = depths_d.numel()
    K = K_b33.to(torch.float64)
    R = src_T_ref_bn44.to(torch.float64)[..., :3, :3]
    t = src_T_ref_bn44.to(torch.float64)[..., :3, 3:4]
    n = torch.zeros(3, dtype=torch.float64, device=K.device)
    n[2] = 1.0
    inv_d = 1.0 / depths_d.to(torch.float64)
    M = R.unsqueeze(2) + (t @ n.view(1, 3)).unsqueeze(2) * inv_d.view(1, 1, -1, 1, 1)
    K_src = K[:, None, None] if K_src_bn33 is None else K_src_bn33.to(torch.float64)[:, :, None]
    Hm = K_src @ M @ torch.linalg.inv(K)[:, None, None]
    ys, xs = torch.meshgrid(
        torch.arange(H, dtype=torch.float64, device=K.device),
        torch.arange(W, dtype=torch.float64, device=K.device),
        indexing="ij",
    )
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(H * W, dtype=torch.float64, device=K.device)])
    proj = Hm @ pix
    z = proj[..., 2, :]
    z_safe = torch.where(z.abs() < 1e-9, torch.full_like(z, 1e-9), z)
    u, v = proj[..., 0, :] / z_safe, proj[..., 1, :] / z_safe
    valid = (z > 1e-9) & (u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5)
    gx = torch.where(valid, (u + 0.5) / W * 2.0 - 1.0, torch.full_like(u, -2.0))
    gy = torch.where(valid, (v + 0.5) / H * 2.0 - 1.0, torch.full_like(v, -2.0))
    grid = torch.stack([gx, gy], dim=-1).to(src_bnchw.dtype).reshape(B * N, D * H, W, 2)
    warped = F.grid_sample(
        src_bnchw.reshape(B * N, C, H, W), grid, mode="bilinear", padding_mode="border", align_corners=False
    )
    warped = warped.reshape(B, N, C, D, H, W).permute(0, 1, 3, 2, 4, 5)
    valid = valid.reshape(B, N, D, H, W)
    return (warped * valid.unsqueeze(3).to(warped.dtype)).to(dtype), valid


class _LegacyMaskMVS(MaskMVSMethod):
    """The networks as they ran before issue 13: fp32 eager, BatchNorm unfolded, inputs padded to 64."""

    def __init__(self, model: MaskMVSModel, device: torch.device) -> None:
        self.precision, self.device, self.source_model = Precision.FP32, device, model
        self.model = copy.deepcopy(model).eval().to(device)
        self.model.masknet.pad_multiple = self.pad = 64
        self._one_pass_input = False  # MaskNet's own concatenation, padding and layout
        self.ref_inv_d = 1.0 / torch.as_tensor(model.config.planes_m, dtype=torch.float32, device=device)


def baseline_estimator(estimator: DepthEstimator) -> DepthEstimator:
    """A copy of a ``maskmvs`` estimator on the pre-issue-13 path.

    That is fp32, BatchNorm, padding 64, the float64 warp and torch's own threads on one batched pass.
    """
    if not isinstance(estimator.method, MaskMVSMethod):
        raise TypeError(f"baseline_estimator: needs a maskmvs estimator, got {estimator.name}")
    base = copy.copy(estimator)
    base.method = _LegacyMaskMVS(estimator.method.source_model, estimator.device)
    base.precision, base.warp = Precision.FP32, legacy_warp_to_planes
    # One batched pass on torch's multi-threaded ops, as before thread mode ``neighbours``.
    base.workers, base._pool = 0, None
    base.intra_op_threads = estimator.workers or estimator.intra_op_threads or torch.get_num_threads()
    return base


@dataclass(frozen=True)
class FrameMessages:
    """One camera frame as the node receives it: Image, CameraInfo and PoseStamped messages."""

    image: Any
    camera_info: Any
    pose: Any


def synthetic_messages(
    camera_hw: tuple[int, int], frames: int, spacing_m: float = 0.06, seed: int = 0
) -> list[FrameMessages]:
    """Render ``frames`` views of a synthetic room, ``spacing_m`` apart along a sideways scan, as rgb8 messages."""
    from maskmvs_ros.msgs import (
        camera_info_from_K,
        image_from_numpy,
        make_header,
        pose_stamped_from_matrix,
        rclpy_types,
    )

    types = rclpy_types()
    h, w = camera_hw
    # fps 1: the scene keeps its objects clear of the path over ``frames`` seconds.
    cfg = SyntheticConfig(width=w, height=h, frames=frames, trajectory=TrajectoryKind.SIDEWAYS, seed=seed, fps=1.0)
    scene, traj, K = sequence_setup(cfg)
    # Render times at equal path length (the scan speeds up and slows down).
    t = np.linspace(0.0, frames - 1.0, 4000)
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(traj.poses_at(t)[:, :3, 3], axis=0), axis=1))])
    if path[-1] < spacing_m * (frames - 1):
        raise ValueError(f"synthetic_messages: the scan is {path[-1]:.2f} m, too short for {frames} frames")
    poses = traj.poses_at(np.interp(np.arange(frames) * spacing_m, path, t))
    rgb, _ = render_views(scene, K, poses, h, w)
    out = []
    for i, (image_hw3, world_T_cam) in enumerate(zip(rgb, poses)):
        header = make_header(1_000_000_000 + i * _STAMP_STEP_NS, "camera_optical_frame", types)
        world_header = make_header(1_000_000_000 + i * _STAMP_STEP_NS, "world", types)
        out.append(
            FrameMessages(
                image_from_numpy(image_hw3, "rgb8", header, types),
                camera_info_from_K(K, w, h, header, types),
                pose_stamped_from_matrix(world_T_cam, world_header, types),
            )
        )
    return out


@dataclass
class RunTimes:
    """Per-frame wall times (ms) of one configuration, medians over the timed frames.

    ``decode``: pose + image message to a prepared job (decode, resize,
    keyframes); ``estimate``: :meth:`DepthPipeline.run`; ``output``: the depth
    and camera_info messages. ``stages``: the estimator's stages on the last
    frame's inputs (upload, warp, masknet, dispnet; ``sweep`` in thread mode
    ``neighbours``, see :func:`_stage_times`). ``threads``: the threading, e.g. ``2 x neighbours``.
    """

    precision: str
    threads: str
    end_to_end_ms: float
    decode_ms: float
    estimate_ms: float
    output_ms: float
    stages_ms: dict[str, float] = field(default_factory=dict)

    @property
    def hz(self) -> float:
        """End-to-end frame rate, Hz."""
        return 1e3 / self.end_to_end_ms


@dataclass
class ProfileResult:
    """One profile: the configuration under test, its baseline and the roofline."""

    name: str
    network_hw: tuple[int, int]
    camera_hw: tuple[int, int]
    neighbours: int
    width: float
    frames: int
    run: RunTimes
    baseline: RunTimes | None
    gflop_per_frame: float
    peaks_gflops: dict[str, float]

    @property
    def speedup(self) -> float | None:
        """Baseline over this run's end-to-end time (None without a baseline)."""
        return None if self.baseline is None else self.baseline.end_to_end_ms / self.run.end_to_end_ms

    @property
    def achieved_gflops(self) -> float:
        """Network GFLOP/s over the MaskNet and DispNet stages (wall time; ``sweep`` includes the warps)."""
        s = self.run.stages_ms
        return self.gflop_per_frame / ((s.get("sweep", s["masknet"]) + s["dispnet"]) / 1e3)

    @property
    def warp_share(self) -> float:
        """The warp's share of the estimator's work: warp over upload + warp + MaskNet + DispNet."""
        s = self.run.stages_ms
        return s["warp"] / sum(s[k] for k in ("upload", "warp", "masknet", "dispnet"))

    def as_dict(self) -> dict[str, object]:
        """The profile as plain data (for the JSON report)."""
        d = asdict(self)
        d.update(
            speedup=self.speedup,
            achieved_gflops=self.achieved_gflops,
            warp_share=self.warp_share,
            hz=self.run.hz,
            baseline_hz=None if self.baseline is None else self.baseline.hz,
        )
        return d


class _Runner:
    """One pipeline fed with messages the way the node feeds it; records per-frame stage times."""

    def __init__(self, params: NodeParams, estimator: DepthEstimator) -> None:
        from maskmvs_ros.msgs import FrameDecoder, rclpy_types

        self.types = rclpy_types()
        self.pipeline = DepthPipeline(params, estimator)
        self.decoder = FrameDecoder.from_params(params)
        self.times: list[tuple[float, float, float]] = []
        self.last_job: Job | None = None
        self.last_result: DepthResult | None = None

    def frame(self, msgs: FrameMessages, record: bool) -> None:
        from maskmvs_ros.msgs import camera_info_from_K, depth_to_image, stamp_ns

        dev = self.pipeline.estimator.device
        t0 = time.perf_counter()
        self.decoder.set_camera_info(msgs.camera_info)
        self.pipeline.add_pose(stamp_ns(msgs.pose.header), self.decoder.decode_pose(msgs.pose))
        rgb_hw3, K_33 = self.decoder.decode_image(msgs.image)
        job = self.pipeline.prepare(stamp_ns(msgs.image.header), rgb_hw3, K_33, msgs.image.header)
        if isinstance(job, Drop):
            if record:
                raise RuntimeError(f"bench: a timed frame was dropped ({job.reason.value}: {job.detail})")
            return
        t1 = time.perf_counter()
        out = self.pipeline.run(job)
        _sync(dev)
        t2 = time.perf_counter()
        h, w = out.depth_hw.shape
        depth_to_image(out.depth_hw, job.token, self.types)
        camera_info_from_K(out.K_33, w, h, job.token, self.types)
        t3 = time.perf_counter()
        self.last_job, self.last_result = job, out.result
        if record:
            self.times.append((t1 - t0, t2 - t1, t3 - t2))

    def result(self, repeats: int) -> RunTimes:
        arr = 1e3 * np.asarray(self.times)
        est = self.pipeline.estimator
        decode_ms, estimate_ms, output_ms = (float(v) for v in np.median(arr, axis=0))
        return RunTimes(
            est.precision.value,
            est.threads_description(),
            float(np.median(arr.sum(axis=1))),
            decode_ms,
            estimate_ms,
            output_ms,
            stages_ms=_stage_times(est, self.last_job, repeats) | self._fusion_ms(repeats),
        )

    def _fusion_ms(self, repeats: int) -> dict[str, float]:
        """``fusion``: ms of the pipeline's temporal fusion of the last estimate, on a copy of its kept frames."""
        fusion, job, result = self.pipeline.fusion, self.last_job, self.last_result
        if fusion is None or job is None or result is None:
            return {}
        probe = copy.deepcopy(fusion)
        while len(probe) < probe.frames:  # a full ring stays full: every timed call does the same work
            probe.fuse(result.depth_hw, result.K_33, job.ref.world_T_cam)

        def fuse() -> np.ndarray:
            return probe.fuse(result.depth_hw, result.K_33, job.ref.world_T_cam)

        return {"fusion": 1e3 * time_call(fuse, torch.device("cpu"), repeats)}


def _uncached(src: SourceImages) -> SourceImages:
    """The same images without their normalised copy, so that a timed warp that reads it pays for making it."""
    return SourceImages(src.images_bnhw3, src.mean_bn3, src.std_bn3)


def _stage_times(est: DepthEstimator, job, repeats: int) -> dict[str, float]:
    """Ms of the estimator's stages on one job's inputs (median of ``repeats``).

    In thread mode ``neighbours`` (``est.workers`` > 0) ``warp`` and
    ``masknet`` are the single-threaded passes of every neighbour one after
    another (the frame's work), and ``sweep`` is the wall time of their
    concurrent run on the workers, as the estimator runs them. ``warp``
    includes normalising the neighbours where the warp reads them
    normalised (fp32, a GPU, the baseline), as ``upload`` did before the
    CPU's uint8 warp.
    """
    dev = est.device
    method = cast(MaskMVSMethod, est.method)  # bench profiles need method maskmvs
    ref = est.prepare(job.ref)
    ns = [est.prepare(n) for n in job.neighbours]
    est.use_threads()
    with torch.inference_mode():
        ref_b3hw, src, K_b33, K_src, T = est.inputs(ref, ns)
        if est.workers:
            views = [(src.neighbours(slice(i, i + 1)), T[:, i : i + 1], K_src[:, i : i + 1]) for i in range(len(ns))]
            warps = [est.sweep_warp(s, K_b33, t, k) for s, t, k in views]
            masks = method.masks(ref_b3hw, warps[0][0])
            return {
                "upload": 1e3 * time_call(lambda: est.inputs(ref, ns), dev, repeats),
                "warp": 1e3
                * time_call(lambda: [est.sweep_warp(_uncached(s), K_b33, t, k) for s, t, k in views], dev, repeats),
                "masknet": 1e3 * time_call(lambda: [method.masks(ref_b3hw, w) for w, _ in warps], dev, repeats),
                "dispnet": 1e3 * time_call(lambda: method.inverse_depth(ref_b3hw, masks), dev, repeats),
                "sweep": 1e3
                * time_call(lambda: est._sweep_per_neighbour(ref_b3hw, src, K_b33, K_src, T), dev, repeats),
            } | _scale_fit_ms(est, ref_b3hw, src, K_b33, K_src, T, method.inverse_depth(ref_b3hw, masks), repeats)
        warped, valid = est.sweep_warp(src, K_b33, T, K_src)
        masks = method.masks(ref_b3hw, warped)
        return {
            "upload": 1e3 * time_call(lambda: est.inputs(ref, ns), dev, repeats),
            "warp": 1e3 * time_call(lambda: est.sweep_warp(_uncached(src), K_b33, T, K_src), dev, repeats),
            "masknet": 1e3 * time_call(lambda: method.masks(ref_b3hw, warped), dev, repeats),
            "dispnet": 1e3 * time_call(lambda: method.inverse_depth(ref_b3hw, masks), dev, repeats),
        } | _scale_fit_ms(est, ref_b3hw, src, K_b33, K_src, T, method.inverse_depth(ref_b3hw, masks), repeats)


def _scale_fit_ms(
    est: DepthEstimator,
    ref_b3hw: torch.Tensor,
    src: SourceImages,
    K_b33: torch.Tensor,
    K_src: torch.Tensor,
    T: torch.Tensor,
    inv_b1hw: torch.Tensor,
    repeats: int,
) -> dict[str, float]:
    """``scale``: ms of the photometric scale fit (its factor map) on the frame's DispNet output (none when off)."""
    fit = est.scale_fit
    if fit is None:
        return {}
    inv = inv_b1hw.float()

    def call() -> object:
        return photometric_scale_map(ref_b3hw, src.normalised_bn3hw, K_b33, K_src, T, inv, fit)

    return {"scale": 1e3 * time_call(call, est.device, repeats)}


def _gflop(est: DepthEstimator, job) -> float:
    """GFLOP of MaskNet + DispNet for one frame, counted on an fp32 copy of the model."""
    method = cast(MaskMVSMethod, est.method)
    fp32 = MaskMVSMethod(method.source_model, Precision.FP32, est.device)
    ns = [est.prepare(n) for n in job.neighbours]
    with torch.inference_mode():
        ref_b3hw, src, K_b33, K_src, T = est.inputs(est.prepare(job.ref), ns)
        warped, _ = est.warp(src, K_b33, T, est._planes_t, K_src)
        with FlopCounterMode(display=False) as counter:
            fp32.inverse_depth(ref_b3hw, fp32.masks(ref_b3hw, warped))
    return counter.get_total_flops() / 1e9


def bench_profile(
    name: str,
    params: NodeParams,
    messages: Sequence[FrameMessages],
    warmup: int = 3,
    baseline: bool = True,
    repeats: int = 5,
    peaks: dict[str, float] | None = None,
) -> ProfileResult:
    """Run ``messages`` end to end through a pipeline built from ``params`` (and its baseline, interleaved).

    The first ``warmup`` frames fill the keyframe buffer and warm the
    caches; every later frame is timed and must produce depth.
    """
    est = DepthEstimator.from_config(params.estimator_config())
    if not isinstance(est.method, MaskMVSMethod):
        raise TypeError(f"bench: profile {name!r} needs method maskmvs, got {est.name}")
    runners = [_Runner(params, est)] + ([_Runner(params, baseline_estimator(est))] if baseline else [])
    for i, msgs in enumerate(messages):
        for r in runners:
            r.frame(msgs, record=i >= warmup)
    results = [r.result(repeats) for r in runners]
    job = cast(Job, runners[0].last_job)  # set by every timed frame
    mc = cast(ModelConfig, est.model_config)  # method maskmvs has weights
    return ProfileResult(
        name,
        (est.height, est.width),
        job.camera_hw,
        len(job.neighbours),
        mc.masknet_width,
        len(messages) - warmup,
        results[0],
        results[1] if baseline else None,
        _gflop(est, job),
        dict(peaks or {}),
    )


def bench_messages(repeats: int = 20) -> dict[str, float]:
    """Ms per call of the maskmvs_ros.msgs hot paths at 640x480 (rclpy message classes)."""
    from maskmvs_ros.msgs import depth_to_image, image_from_numpy, image_to_rgb, make_header, rclpy_types

    types = rclpy_types()
    header = make_header(0, "camera_optical_frame", types)
    rgb = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    msg = image_from_numpy(rgb, "rgb8", header, types)
    depth = np.random.default_rng(1).uniform(0.5, 5, (480, 640)).astype(np.float32)
    cpu = torch.device("cpu")
    t_in = time_call(lambda: image_to_rgb(msg), cpu, repeats)
    t_out = time_call(lambda: depth_to_image(depth, header, types), cpu, repeats)
    return {"rgb8_640x480_to_numpy_ms": 1e3 * t_in, "depth_640x480_to_32FC1_msg_ms": 1e3 * t_out}
