"""CPU and CUDA give the same depth; the CUDA hot loop synchronises once. Skipped without CUDA."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from maskmvs_ros.core.estimator import DepthEstimator
from maskmvs_ros.core.estimator_config import EstimatorConfig
from maskmvs_ros.core.precision import Precision
from maskmvs_ros.types import PosedImage

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


@pytest.fixture(scope="module")
def views() -> list[PosedImage]:
    """Three 640x480 views of a rendered room, 6 cm apart (the bench's frames)."""
    from maskmvs_ros.cli.bench_engine import synthetic_messages
    from maskmvs_ros.msgs import FrameDecoder, stamp_ns

    decoder = FrameDecoder()
    out = []
    for m in synthetic_messages((480, 640), 3):
        decoder.set_camera_info(m.camera_info)
        rgb, K = decoder.decode_image(m.image)
        out.append(PosedImage(rgb.copy(), K, decoder.decode_pose(m.pose), stamp_ns(m.image.header)))
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b) / b


@pytest.mark.parametrize(("height", "width"), [(0, 0), (240, 320)])
def test_cuda_matches_cpu(views, height: int, width: int) -> None:
    cpu = DepthEstimator.from_config(EstimatorConfig(device="cpu", precision="fp32", height=height, width=width))
    ref = cpu.estimate(views[1], [views[0], views[2]])
    gpu32 = DepthEstimator.from_config(EstimatorConfig(device="cuda", precision="fp32", height=height, width=width))
    out = gpu32.estimate(views[1], [views[0], views[2]])
    # TF32 convolutions on Ampere and later keep about 3 decimal digits.
    assert _rel(out.depth_hw, ref.depth_hw).mean() < 5e-3
    assert np.abs(out.masks_dhw - ref.masks_dhw).mean() < 5e-3
    np.testing.assert_array_equal(out.K_33, ref.K_33)
    auto = DepthEstimator.from_config(EstimatorConfig(device="cuda", height=height, width=width))
    assert auto.precision is Precision.FP16
    half = auto.estimate(views[1], [views[0], views[2]])
    assert _rel(half.depth_hw, ref.depth_hw).mean() < 0.01
    assert np.percentile(_rel(half.depth_hw, ref.depth_hw), 99) < 0.08


def test_cuda_estimate_synchronises_once(views) -> None:
    """Only the one device-to-host copy of the results waits for the GPU."""
    est = DepthEstimator.from_config(EstimatorConfig(device="cuda"))
    est.estimate(views[1], [views[0], views[2]])  # first call: caches, cuDNN plans
    torch.cuda.set_sync_debug_mode("warn")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            est.estimate(views[1], [views[0], views[2]])
    finally:
        torch.cuda.set_sync_debug_mode("default")
    syncs = [w for w in caught if "synchroniz" in str(w.message)]
    assert len(syncs) <= 1, [str(w.message) for w in syncs]
