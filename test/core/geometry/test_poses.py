"""Pose and intrinsics helpers: validation, inversion, relative poses, K scaling."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from maskmvs_ros.core.geometry.poses import check_intrinsics, check_pose, invert_pose, relative_pose, scale_intrinsics
from maskmvs_ros.errors import GeometryError, MaskMVSError

RNG = np.random.default_rng(3)


def _random_pose() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(RNG.normal(size=3))[0]
    T[:3, 3] = RNG.uniform(-3.0, 3.0, 3)
    return T


class TestCheckPose:
    def test_accepts_rigid_transform(self) -> None:
        T = _random_pose()
        out = check_pose(T.astype(np.float32))
        assert out.dtype == np.float64 and out.shape == (4, 4)

    @pytest.mark.parametrize(
        ("edit", "match"),
        [
            (lambda T: T[:3], r"shape \(4, 4\), got \(3, 4\)"),
            (lambda T: np.where(np.eye(4, dtype=bool), np.nan, T), "not finite"),
            (lambda T: T + np.diag([0.0, 0.0, 0.0, 1.0]), "bottom row"),
            (lambda T: T @ np.diag([1.0, 1.0, -1.0, 1.0]), "rotation"),  # a reflection
            (lambda T: T @ np.diag([2.0, 1.0, 1.0, 1.0]), "rotation"),  # a scale
        ],
    )
    def test_rejects_bad_pose_naming_the_field(self, edit, match) -> None:
        bad = edit(_random_pose())
        with pytest.raises(GeometryError, match=match) as info:
            check_pose(bad, name="ref.world_T_cam")
        assert str(info.value).startswith("ref.world_T_cam:")
        assert isinstance(info.value, MaskMVSError)

    def test_inf_translation_is_not_finite(self) -> None:
        T = np.eye(4)
        T[0, 3] = np.inf
        with pytest.raises(GeometryError, match="not finite"):
            check_pose(T)


class TestCheckIntrinsics:
    def test_accepts_pinhole(self) -> None:
        K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
        np.testing.assert_array_equal(check_intrinsics(K), K)

    @pytest.mark.parametrize(
        ("K", "match"),
        [
            (np.eye(4), r"shape \(3, 3\)"),
            (np.array([[np.nan, 0, 1], [0, 1, 1], [0, 0, 1.0]]), "not finite"),
            (np.array([[-5.0, 0, 1], [0, 5, 1], [0, 0, 1.0]]), "fx=-5.0"),
            (np.array([[5.0, 0, 1], [0, 0, 1], [0, 0, 1.0]]), "fy=0.0"),
        ],
    )
    def test_rejects_bad_K(self, K, match) -> None:
        with pytest.raises(GeometryError, match=match) as info:
            check_intrinsics(K, name="neighbours[1].K_33")
        assert "neighbours[1].K_33" in str(info.value)


class TestPoseAlgebra:
    def test_invert_pose_round_trip(self) -> None:
        for _ in range(5):
            T = _random_pose()
            np.testing.assert_allclose(invert_pose(T) @ T, np.eye(4), atol=1e-12)
            np.testing.assert_allclose(invert_pose(T), np.linalg.inv(T), atol=1e-12)

    def test_relative_pose_maps_reference_points_into_source(self) -> None:
        world_T_ref, world_T_src = _random_pose(), _random_pose()
        src_T_ref = relative_pose(world_T_ref, world_T_src)
        X_ref = np.array([0.3, -0.2, 2.5, 1.0])
        X_world = world_T_ref @ X_ref
        np.testing.assert_allclose(src_T_ref @ X_ref, np.linalg.inv(world_T_src) @ X_world, atol=1e-12)

    def test_relative_pose_of_same_camera_is_identity(self) -> None:
        T = _random_pose()
        np.testing.assert_allclose(relative_pose(T, T), np.eye(4), atol=1e-12)

    def test_pure_translation_along_x(self) -> None:
        """A source camera 0.1 m to the right sees reference points 0.1 m further left."""
        world_T_src = np.eye(4)
        world_T_src[0, 3] = 0.1
        np.testing.assert_allclose(relative_pose(np.eye(4), world_T_src)[:3, 3], [-0.1, 0.0, 0.0])


class TestScaleIntrinsics:
    K = np.array([[520.0, 0.0, 319.5], [0.0, 515.0, 239.5], [0.0, 0.0, 1.0]])

    def test_halving_keeps_the_centre_at_the_centre(self) -> None:
        K2 = scale_intrinsics(self.K, (480, 640), (240, 320))
        np.testing.assert_allclose(K2, [[260.0, 0.0, 159.5], [0.0, 257.5, 119.5], [0.0, 0.0, 1.0]])
        assert self.K[0, 2] == 319.5, "the input must not be modified"

    def test_round_trip(self) -> None:
        K2 = scale_intrinsics(scale_intrinsics(self.K, (480, 640), (97, 131)), (97, 131), (480, 640))
        np.testing.assert_allclose(K2, self.K, atol=1e-9)

    def test_matches_cv2_resize(self) -> None:
        """A bright point projected with the scaled K lands where cv2.resize puts it."""
        X = np.array([0.21, -0.13, 1.7])
        p = self.K @ X
        u, v = p[0] / p[2], p[1] / p[2]
        img = np.zeros((480, 640), np.float32)
        # A smooth blob (sigma 6 px) centred on the projection, so area resizing keeps its centroid.
        yy, xx = np.mgrid[0:480, 0:640]
        img[:] = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 6.0**2))
        small = cv2.resize(img, (160, 120), interpolation=cv2.INTER_AREA)
        Ks = scale_intrinsics(self.K, (480, 640), (120, 160))
        q = Ks @ X
        ys, xs = np.mgrid[0:120, 0:160]
        cu, cv_ = (small * xs).sum() / small.sum(), (small * ys).sum() / small.sum()
        assert cu == pytest.approx(q[0] / q[2], abs=0.02)
        assert cv_ == pytest.approx(q[1] / q[2], abs=0.02)
