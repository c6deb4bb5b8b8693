"""Temporal fusion on exact plane scenes: what agrees is averaged, what does not is left alone."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from maskmvs_ros.core.fusion import DepthFusion
from maskmvs_ros.errors import EstimatorError

H, W = 120, 160
K = np.array([[140.0, 0.0, 79.5], [0.0, 140.0, 59.5], [0.0, 0.0, 1.0]])


def _pose(x_m: float, y_m: float = 0.0, z_m: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world: optical axis along world +z, turned by ``yaw_deg`` about the camera's y axis."""
    a = np.deg2rad(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]]
    T[:3, 3] = [x_m, y_m, z_m]
    return T


def _turned(world_T_cam: np.ndarray, rvec_deg: tuple[float, float, float]) -> np.ndarray:
    """``world_T_cam`` turned about its own camera axes by the rotation vector ``rvec_deg`` (degrees)."""
    T = world_T_cam.copy()
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.deg2rad(np.asarray(rvec_deg, dtype=np.float64)))[0]
    return T


def _plane_depth(world_T_cam: np.ndarray, normal: np.ndarray, offset_m: float, K_33: np.ndarray = K) -> np.ndarray:
    """Exact depth (m) of the world plane ``normal . X = offset_m`` seen from ``world_T_cam`` through ``K_33``."""
    v, u = np.mgrid[0:H, 0:W]
    rays = np.tensordot(np.linalg.inv(K_33), np.stack([u, v, np.ones((H, W))]), 1)  # z = 1
    R, c = world_T_cam[:3, :3], world_T_cam[:3, 3]
    dirs = np.tensordot(R, rays, 1)
    with np.errstate(divide="ignore"):
        depth = (offset_m - normal @ c) / np.tensordot(normal, dirs, 1)
    return np.where(depth > 0, depth, np.nan).astype(np.float32)


FRONT = (np.array([0.0, 0.0, 1.0]), 2.0)  # a wall 2 m ahead of the first camera
SLANT = (np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0]), 2.0)


def test_the_first_frame_comes_back_unchanged_and_is_kept() -> None:
    fusion = DepthFusion(4, 0.3)
    depth = _plane_depth(_pose(0.0), *FRONT)
    out = fusion.fuse(depth, K, _pose(0.0))
    assert np.array_equal(out, depth) and out is not depth
    assert len(fusion) == 1


def test_exact_estimates_of_a_wall_fuse_to_the_same_depth() -> None:
    """A translating camera and a fronto-parallel wall: every kept estimate says the same depth."""
    fusion = DepthFusion(8, 0.3)
    for i in range(6):
        pose = _pose(0.03 * i, 0.01 * i, 0.05 * i)
        depth = _plane_depth(pose, *FRONT)
        out = fusion.fuse(depth, K, pose)
    np.testing.assert_allclose(out, depth, rtol=1e-5)


def test_exact_estimates_of_a_slanted_plane_fuse_to_it_with_rotations_and_other_intrinsics() -> None:
    """A turning camera (all three axes), every other frame with another K (focal, skew, principal point).

    Any error in a transform, a K or the rounding to the kept pixel moves the fused depth off the plane:
    measured 2.6e-4 mean relative error for the fusion as written, 4.3e-2 with a transposed rotation and
    1.3e-3 with the kept pixel floored instead of rounded.
    """
    K2 = np.array([[120.0, 0.8, 81.0], [0.0, 125.0, 58.0], [0.0, 0.0, 1.0]])
    fusion = DepthFusion(8, 0.3)
    for i in range(9):
        pose = _turned(_pose(0.03 * i, -0.02 * i, 0.02 * i), (1.5 * i, -1.0 * i, 2.0 * i))
        K_i = K2 if i % 2 == 0 else K  # the new frame's K too
        truth = _plane_depth(pose, *SLANT, K_33=K_i)
        out = fusion.fuse(truth, K_i, pose)
    assert np.nanmean(np.abs(out / truth - 1.0)) < 5e-4
    assert np.array_equal(np.isnan(out), np.isnan(truth))


def test_noisy_estimates_of_a_slanted_plane_average_towards_the_truth() -> None:
    """Independent 5% errors per frame: the fused last frame is much closer to the truth than its raw estimate."""
    rng = np.random.default_rng(0)
    fusion = DepthFusion(8, 0.3)
    for i in range(9):
        pose = _pose(0.02 * i, 0.0, 0.01 * i, yaw_deg=0.5 * i)
        truth = _plane_depth(pose, *SLANT)
        noisy = (truth * np.exp(rng.normal(0.0, 0.05, truth.shape))).astype(np.float32)
        out = fusion.fuse(noisy, K, pose)
    raw_err = np.nanmean(np.abs(noisy - truth) / truth)
    fused_err = np.nanmean(np.abs(out - truth) / truth)
    assert fused_err < 0.5 * raw_err, (fused_err, raw_err)  # 8 kept views: about 1/3 where all overlap
    assert abs(np.nanmedian(out / truth) - 1.0) < 0.005  # and without a bias


def test_what_disagrees_is_not_averaged() -> None:
    """A box moves in front of the wall: the new estimate (1 m) keeps its own depth."""
    fusion = DepthFusion(8, 0.3)
    for i in range(4):
        fusion.fuse(_plane_depth(_pose(0.02 * i), *FRONT), K, _pose(0.02 * i))
    box = _plane_depth(_pose(0.08), np.array([0.0, 0.0, 1.0]), 1.0)
    assert np.array_equal(fusion.fuse(box, K, _pose(0.08)), box)


@pytest.mark.parametrize(("tolerance", "averaged"), [(0.3, True), (0.2, False)])
def test_the_tolerance_is_relative_to_the_new_inverse_depth(tolerance: float, averaged: bool) -> None:
    """Kept wall at 2 m, the new one at 1.5 m: inverse depths 0.5 and 2/3, 25% of the new one apart, 33% of the kept."""
    fusion = DepthFusion(2, tolerance)
    fusion.fuse(_plane_depth(_pose(0.0), *FRONT), K, _pose(0.0))
    near = np.full((H, W), 1.5, np.float32)
    out = fusion.fuse(near, K, _pose(0.0))
    if averaged:
        np.testing.assert_allclose(out, 2.0 / (1 / 1.5 + 1 / 2.0), rtol=1e-5)  # the mean inverse depth
    else:
        assert np.array_equal(out, near)


def test_far_from_the_world_origin_gives_the_same_fusion() -> None:
    """Poses 100 km from the origin, the camera travelling along its view: the same fused depth."""
    outs = []
    for shift in (0.0, 1.0e5):
        fusion = DepthFusion(4, 0.3)
        noise = np.random.default_rng(2)
        for i in range(5):
            pose = _pose(0.02 * i + shift, shift, 0.05 * i - shift)
            truth = _plane_depth(_pose(0.02 * i, 0.0, 0.05 * i), *SLANT)
            out = fusion.fuse((truth * np.exp(noise.normal(0.0, 0.05, truth.shape))).astype(np.float32), K, pose)
        outs.append(out)
    np.testing.assert_allclose(outs[1], outs[0], rtol=1e-5)


def test_invalid_kept_pixels_are_never_averaged_in() -> None:
    """A kept frame without any valid pixel, whose camera sits where it would agree with the new depth.

    The kept camera is 1 m ahead of the new one and the new estimate says 1.2 m: an invalid kept pixel read as
    a point at the kept camera (1 m, within 30% in inverse depth) would be averaged in.
    """
    fusion = DepthFusion(2, 0.3)
    fusion.fuse(np.full((H, W), np.nan, np.float32), K, _pose(0.0, 0.0, 1.0))
    new = np.full((H, W), 1.2, np.float32)
    assert np.array_equal(fusion.fuse(new, K, _pose(0.0)), new)


def test_invalid_pixels_stay_invalid_and_kept_ones_are_ignored() -> None:
    fusion = DepthFusion(4, 0.3)
    kept = _plane_depth(_pose(0.0), *FRONT) * np.float32(1.1)
    kept[:, : W // 2] = np.nan
    fusion.fuse(kept, K, _pose(0.0))
    new = _plane_depth(_pose(0.0), *FRONT)
    new[0, 0] = np.nan
    new[1, 1] = 0.0
    out = fusion.fuse(new, K, _pose(0.0))
    assert np.isnan(out[0, 0]) and out[1, 1] == 0.0
    assert np.array_equal(out[2:, : W // 2 - 1], new[2:, : W // 2 - 1])  # nothing kept there
    np.testing.assert_allclose(out[:, W // 2 + 1 :], 2.0 / ((1.0 + 1 / 1.1) / 2.0), rtol=1e-5)


def test_a_camera_facing_away_contributes_nothing() -> None:
    fusion = DepthFusion(4, 0.3)
    back = _pose(0.0, yaw_deg=180.0)
    fusion.fuse(np.full((H, W), 2.0, np.float32), K, back)  # a wall 2 m behind the new camera
    new = _plane_depth(_pose(0.0), *FRONT)
    assert np.array_equal(fusion.fuse(new, K, _pose(0.0)), new)


def test_a_point_behind_a_kept_camera_is_not_looked_up_there() -> None:
    """The kept camera is 0.5 m beyond the new estimate's wall (2 m), facing the same way: the new points are behind
    it. Projected anyway they would land on its pixels, whose points (0.2 m ahead of it, 2.7 m from the new camera)
    are within 30% in inverse depth.
    """
    fusion = DepthFusion(2, 0.3)
    fusion.fuse(np.full((H, W), 0.2, np.float32), K, _pose(0.0, 0.0, 2.5))
    new = np.full((H, W), 2.0, np.float32)
    assert np.array_equal(fusion.fuse(new, K, _pose(0.0)), new)


def test_a_kept_point_behind_the_new_camera_is_never_averaged_in() -> None:
    """Whatever the tolerance: the kept camera 1 m behind the new one sees points 0.5 m behind the new camera."""
    fusion = DepthFusion(2, 6.0)  # |-2 - 0.5| <= 6 x 0.5: only the sign keeps it out
    fusion.fuse(np.full((H, W), 0.5, np.float32), K, _pose(0.0, 0.0, -1.0))
    new = np.full((H, W), 2.0, np.float32)
    assert np.array_equal(fusion.fuse(new, K, _pose(0.0)), new)


def test_the_last_frames_are_kept_and_a_reset_forgets_them() -> None:
    fusion = DepthFusion(3, 0.3)
    for i in range(5):
        fusion.fuse(_plane_depth(_pose(0.02 * i), *FRONT) * np.float32(1.0 + 0.1 * i), K, _pose(0.02 * i))
    assert len(fusion) == 3
    # Kept: frames 2, 3, 4 (1.2, 1.3, 1.4 times the wall's depth): their mean with the new one in inverse depth.
    new = _plane_depth(_pose(0.1), *FRONT) * np.float32(1.3)
    expected = 4.0 / (1 / (2.0 * 1.2) + 1 / (2.0 * 1.3) + 1 / (2.0 * 1.4) + 1 / (2.0 * 1.3))
    np.testing.assert_allclose(np.median(fusion.fuse(new, K, _pose(0.1))), expected, rtol=1e-4)
    fusion.reset()
    assert len(fusion) == 0
    assert np.array_equal(fusion.fuse(new, K, _pose(0.1)), new)


def test_another_size_starts_over() -> None:
    fusion = DepthFusion(3, 0.3)
    fusion.fuse(_plane_depth(_pose(0.0), *FRONT), K, _pose(0.0))
    small = np.full((60, 80), 2.0, np.float32)
    assert np.array_equal(fusion.fuse(small, K / np.array([[2.0], [2.0], [1.0]]), _pose(0.0)), small)
    assert len(fusion) == 1


def test_bad_arguments_name_the_field() -> None:
    with pytest.raises(EstimatorError, match="fusion frames: need >= 1, got 0"):
        DepthFusion(0, 0.3)
    with pytest.raises(EstimatorError, match="fusion tolerance: need > 0, got 0.0"):
        DepthFusion(2, 0.0)
    with pytest.raises(EstimatorError, match=r"fusion depth_hw: expected a non-empty \(H, W\) map, got shape \(5,\)"):
        DepthFusion(2, 0.3).fuse(np.ones(5, np.float32), K, np.eye(4))
