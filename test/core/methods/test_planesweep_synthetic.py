"""The classical plane-sweep baseline on the synthetic generator's scenes (issue 3)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from maskmvs_ros.core.estimator import DepthEstimator
from maskmvs_ros.core.estimator_config import EstimatorConfig
from maskmvs_ros.core.methods import PlaneSweepMethod
from maskmvs_ros.core.metrics import compute_metrics
from maskmvs_ros.core.planes import DepthHistogram, histogram_planes
from maskmvs_ros.data.synthetic import (
    SyntheticConfig,
    fronto_parallel_plane_scene,
    generate_sequence,
    pinhole_K,
    render_views,
)
from maskmvs_ros.stream.keyframes import select_neighbours
from maskmvs_ros.types import PosedImage

H, W = 96, 128


def _estimator(cost: str, d_min: float, d_max: float) -> DepthEstimator:
    cfg = EstimatorConfig(
        method="planesweep",
        planes="inverse",
        plane_min_depth_m=d_min,
        plane_max_depth_m=d_max,
        num_planes=16,
        height=H,
        width=W,
        cost=cost,
        device="cpu",
    )
    return DepthEstimator.from_config(cfg)


def _pose(x: float, y: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[0, 3], T[1, 3] = x, y
    return T


@pytest.mark.parametrize("cost", ["zncc", "sad"])
@pytest.mark.parametrize("depth_m", [1.3, 3.1])
def test_fronto_parallel_plane_within_one_plane_spacing(cost: str, depth_m: float) -> None:
    est = _estimator(cost, 0.5, 10.0)
    scene = fronto_parallel_plane_scene(depth_m, "noise", seed=4)
    K = pinhole_K(W, H, 110.0)
    poses = np.stack([_pose(0.0), _pose(0.12), _pose(-0.08, 0.05)])
    rgb, gt = render_views(scene, K, poses, H, W)
    views = [PosedImage(rgb[i], K, poses[i], i) for i in range(3)]
    res = est.estimate(views[0], views[1:])
    planes = est.planes_m
    i = int(np.searchsorted(planes, depth_m))
    spacing = planes[min(i, len(planes) - 1)] - planes[max(i - 1, 0)]
    err = np.abs(res.depth_hw - gt[0])
    assert np.mean(err <= spacing) >= 0.95, f"only {np.mean(err <= spacing):.3f} within {spacing:.3f} m"


def _indoor_histogram_planes() -> np.ndarray:
    """Histogram planes (paper Sec. 3.1) of the indoor profile, from seeds not used for evaluation."""
    hist = DepthHistogram(d_max=12.0)
    for seed in range(100, 106):
        for f in generate_sequence(SyntheticConfig(width=64, height=48, frames=10, seed=seed, profile="indoor")):
            hist.add(f.depth_hw)
    return histogram_planes(hist, 16, 0.02, 1.0)


@pytest.mark.parametrize("cost", ["zncc", "sad"])
def test_planesweep_beats_constant_median_on_indoor_profile(cost: str) -> None:
    est = DepthEstimator(PlaneSweepMethod(cost, 7), _indoor_histogram_planes(), 120, 160, torch.device("cpu"))
    ours, oracle = [], []
    for seed in range(1, 5):
        cfg = SyntheticConfig(width=160, height=120, frames=24, seed=seed, profile="indoor", trajectory="sideways")
        frames = list(generate_sequence(cfg))
        for i in (13, 23):
            f = frames[i]
            past = [PosedImage(x.image_hw3, x.K_33, x.world_T_cam, x.stamp_ns) for x in frames[:i]]
            sel = select_neighbours(f.world_T_cam, f.stamp_ns, past, 2, 2.0)
            if not sel.neighbours:  # the camera may pause; such frames get no depth
                continue
            res = est.estimate(PosedImage(f.image_hw3, f.K_33, f.world_T_cam, f.stamp_ns), sel.neighbours)
            ours.append(compute_metrics(res.depth_hw, f.depth_hw, 0.3, 10.0).l1_rel)
            median = np.full_like(f.depth_hw, np.nanmedian(f.depth_hw))
            oracle.append(compute_metrics(median, f.depth_hw, 0.3, 10.0).l1_rel)
    assert len(ours) >= 6
    assert np.mean(ours) < 0.85 * np.mean(oracle), (np.mean(ours), np.mean(oracle))


def test_low_texture_plane_gives_low_confidence() -> None:
    est = _estimator("zncc", 0.5, 10.0)
    K = pinhole_K(W, H, 110.0)
    poses = np.stack([_pose(0.0), _pose(0.12)])
    conf = {}
    for tex in ("noise", "low"):
        rgb, _ = render_views(fronto_parallel_plane_scene(2.0, tex, seed=2), K, poses, H, W)
        res = est.estimate(PosedImage(rgb[0], K, poses[0], 0), [PosedImage(rgb[1], K, poses[1], 1)])
        conf[tex] = float(np.median(res.confidence_hw))
    assert conf["low"] < conf["noise"], conf
