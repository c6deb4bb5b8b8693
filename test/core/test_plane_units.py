"""Plane-relative output (maskmvs_ros.core.plane_units) and the maskmvs plane settings it enables."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from maskmvs_ros.core.estimator import DepthEstimator
from maskmvs_ros.core.estimator_config import EstimatorConfig, Method
from maskmvs_ros.core.model import default_weights_path
from maskmvs_ros.core.plane_units import reference_to_inverse_depth
from maskmvs_ros.core.planes import inverse_depth_planes, save_planes
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.types import PosedImage

REF_INV = torch.as_tensor(1.0 / inverse_depth_planes(0.5, 10.0, 16), dtype=torch.float32)


def test_the_reference_planes_map_to_themselves() -> None:
    h = torch.rand(2, 1, 8, 9) * 2.5  # beyond both ends too
    np.testing.assert_allclose(reference_to_inverse_depth(h, REF_INV, REF_INV), h, rtol=1e-6, atol=1e-6)


def test_inverse_uniform_planes_map_affinely_per_sample() -> None:
    near_far = [(0.2, 1.5), (1.0, 40.0)]
    inv_bd = torch.stack(
        [torch.as_tensor(1.0 / inverse_depth_planes(n, f, 16), dtype=torch.float32) for n, f in near_far]
    )
    h = torch.rand(2, 1, 5, 7) * 2.2
    out = reference_to_inverse_depth(h, REF_INV, inv_bd)
    for b, (near, far) in enumerate(near_far):
        u = (h[b] - 0.1) / (2.0 - 0.1)  # soft plane index / (D - 1): far plane 0, near plane 1
        expected = 1 / far + u * (1 / near - 1 / far)
        np.testing.assert_allclose(out[b], expected, rtol=1e-5, atol=1e-6)
    # the planes themselves land on the planes
    out = reference_to_inverse_depth(REF_INV.view(1, 1, 1, 16), REF_INV, inv_bd[:1])
    np.testing.assert_allclose(out.reshape(-1), inv_bd[0], rtol=1e-5)


def test_histogram_planes_are_piecewise_linear_and_differentiable() -> None:
    planes = torch.as_tensor([0.9, 1.0, 1.2, 1.5, 2.0, 2.2, 2.5, 3.0, 3.3, 3.6, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    h = ((REF_INV[4] + REF_INV[5]) / 2).view(1, 1, 1, 1).requires_grad_(True)  # half way between planes 4 and 5
    out = reference_to_inverse_depth(h, REF_INV, 1.0 / planes)
    assert float(out.detach()) == pytest.approx((1 / 2.0 + 1 / 2.2) / 2, rel=1e-6)
    out.sum().backward()
    assert float(h.grad) == pytest.approx((1 / 2.0 - 1 / 2.2) / float(REF_INV[4] - REF_INV[5]), rel=1e-5)


def test_plane_count_mismatch_is_refused() -> None:
    with pytest.raises(ValueError, match="16 planes"):
        reference_to_inverse_depth(torch.ones(1, 1, 2, 2), REF_INV, REF_INV[:8])


def _textured_views(scale: float, with_gt: bool = False):
    """A real-size synthetic frame and two neighbours, the scene scaled by ``scale`` (and the GT depth, m)."""
    from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence

    frames = list(generate_sequence(SyntheticConfig(width=320, height=240, frames=9, seed=21, scene_scale=scale)))
    views = [PosedImage(f.image_hw3, f.K_33, f.world_T_cam, f.stamp_ns) for f in frames]
    return (views[4], [views[0], views[8]]) + ((frames[4].depth_hw,) if with_gt else ())


def _maskmvs(**kw: object) -> DepthEstimator:
    if not default_weights_path().is_file():
        pytest.skip("no shipped weights in this checkout")
    return DepthEstimator.from_config(EstimatorConfig(method=Method.MASKMVS, device="cpu", threads=2, **kw))


def test_maskmvs_scales_with_its_planes() -> None:
    """A scene scaled by s, swept with planes scaled by s, gives the same images, warps and masks: depth x s.

    fp32, so that the comparison is not limited by bf16 rounding (about 0.4 %).
    """
    ref, nbrs = _textured_views(1.0)
    base = _maskmvs(planes="inverse", plane_min_depth_m=0.5, plane_max_depth_m=10.0, precision="fp32").estimate(
        ref, nbrs
    )
    auto = _maskmvs(precision="fp32").estimate(ref, nbrs)
    np.testing.assert_array_equal(auto.depth_hw, base.depth_hw)  # the shipped weights' planes are 0.5-10 m
    s = 0.2
    ref_s, nbrs_s = _textured_views(s)
    near = _maskmvs(planes="inverse", plane_min_depth_m=0.5 * s, plane_max_depth_m=10.0 * s, precision="fp32").estimate(
        ref_s, nbrs_s
    )
    np.testing.assert_allclose(near.depth_hw, s * base.depth_hw, rtol=2e-3)
    # the fixed room planes cannot represent the near scene
    fixed = _maskmvs(precision="fp32").estimate(ref_s, nbrs_s)
    assert np.median(np.abs(fixed.depth_hw / near.depth_hw - 1)) > 0.5


def test_maskmvs_plane_count_must_match_the_weights(tmp_path) -> None:
    path = tmp_path / "eight.yaml"
    save_planes(path, inverse_depth_planes(0.3, 3.0, 8))
    with pytest.raises(ConfigError, match="gives 8 planes.*trained with 16"):
        _maskmvs(planes=str(path))


@pytest.mark.parametrize("scale", [0.25, 3.0])
def test_adaptive_planes_follow_the_scene_and_reset(scale: float) -> None:
    """Planes start at 0.5-10 m; the scene is 4x nearer or 3x farther than a room. They converge to it."""
    ref, nbrs, gt = _textured_views(scale, with_gt=True)
    gt = cv2.resize(gt, (160, 128), interpolation=cv2.INTER_NEAREST)
    est = _maskmvs(planes="adaptive", plane_min_depth_m=0.5, plane_max_depth_m=10.0)
    start = est.planes_m.copy()
    outs = []
    for _ in range(6):
        before = est.planes_m.copy()
        outs.append(est.estimate(ref, nbrs))
        np.testing.assert_array_equal(outs[-1].planes_m, before)  # each frame reports the planes it used
    ratio = np.median(outs[-1].depth_hw) / np.sqrt(est.planes_m[0] * est.planes_m[-1])
    assert ratio == pytest.approx(1.0, rel=0.05)  # converged: the median sits at the planes' centre
    np.testing.assert_allclose(est.planes_m / start, est.planes_m[0] / start[0])  # same shape, scaled
    l1_rel = [float(np.mean(np.abs(o.depth_hw - gt) / gt)) for o in outs]
    assert l1_rel[-1] < 0.2 and l1_rel[-1] < 0.5 * l1_rel[0], l1_rel
    est.reset_planes()
    np.testing.assert_array_equal(est.planes_m, start)
