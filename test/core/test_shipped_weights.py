"""Regression test of the shipped weights on real frames from ../shared/data (issue 7).

A change that breaks the weights, the estimator or the neighbour selection
fails here: on held-out 7-Scenes frames L1-rel must stay well inside the
0.25 bar and beat the per-frame oracle median (measured with the weights of
session 11: 0.117 vs 0.392 with this selection). On TUM fr3 cabinet (a scene
unlike the training data) it must beat the oracle too (measured 0.192 vs 0.233
here, 0.187 vs 0.218 on all frames in ``make eval``) and stay under 0.22.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from maskmvs_ros.core.estimator import DepthEstimator
from maskmvs_ros.core.estimator_config import EstimatorConfig
from maskmvs_ros.core.metrics import compute_metrics
from maskmvs_ros.core.model import default_weights_path
from maskmvs_ros.data.datasets.sevenscenes import load_sevenscenes
from maskmvs_ros.data.datasets.tum import load_tum
from maskmvs_ros.stream.keyframes import KeyframeConfig, select_neighbours
from maskmvs_ros.types import PosedImage


def _evaluate(frames, refs, est: DepthEstimator) -> tuple[float, float]:
    """Mean L1-rel of ``est`` and of the per-frame GT-median guess over ``refs``.

    Neighbours are the keyframe penalty's best two among the earlier frames;
    GT is reduced to the network resolution by nearest neighbour.
    """
    views = [PosedImage(f.image_hw3, f.K_33, f.world_T_cam, f.stamp_ns) for f in frames]
    ours, oracle = [], []
    for i in refs:
        ref = views[i]
        sel = select_neighbours(ref.world_T_cam, ref.stamp_ns, views[:i], 2, 2.0, config=KeyframeConfig())
        assert sel.neighbours, sel.reason
        res = est.estimate(ref, sel.neighbours)
        h, w = res.depth_hw.shape
        gt = cv2.resize(frames[i].depth_hw, (w, h), interpolation=cv2.INTER_NEAREST)
        ours.append(compute_metrics(res.depth_hw, gt).l1_rel)
        oracle.append(compute_metrics(np.full_like(gt, np.nanmedian(gt)), gt).l1_rel)
    return float(np.mean(ours)), float(np.mean(oracle))


@pytest.fixture(scope="module")
def estimator() -> DepthEstimator:
    path = default_weights_path()
    assert path.is_file(), f"shipped weights missing: {path}"
    assert path.stat().st_size <= 20e6
    return DepthEstimator.from_config(EstimatorConfig(method="maskmvs", device="cpu"))


def test_shipped_weights_on_held_out_7scenes(shared_data, estimator) -> None:
    frames = load_sevenscenes(shared_data / "7scenes-redkitchen", frames=slice(800, 1000, 3))
    ours, oracle = _evaluate(frames, range(20, len(frames), 9), estimator)
    assert ours < 0.17, (ours, oracle)
    assert ours < oracle, (ours, oracle)


def test_shipped_weights_on_tum_cabinet(shared_data, estimator) -> None:
    frames = load_tum(shared_data / "tum-fr3-cabinet")
    ours, oracle = _evaluate(frames, range(4, len(frames), 8), estimator)
    assert ours < 0.22, (ours, oracle)
    assert ours < oracle, (ours, oracle)
