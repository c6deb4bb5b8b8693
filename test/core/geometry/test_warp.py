"""Plane homographies and batched plane warping against an analytic textured plane.

The renderer here is exact: every pixel of a camera is back-projected onto
the world plane ``z = d`` (metres) and coloured by a smooth procedural
texture of the plane coordinates, so two renders share the same surface
colour and the only error left in a warp is bilinear sampling. It is also
used by ``test/core/test_estimator.py``.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import pytest
import torch

from maskmvs_ros.core.geometry.poses import invert_pose, relative_pose
from maskmvs_ros.core.geometry.warp import (
    _EDGE_TOL_PX,
    _OUTSIDE,
    _warp_planes_grid,
    plane_homographies,
    rgbw_buffer,
    warp_images_to_planes,
    warp_to_planes,
)
from maskmvs_ros.core.images import SourceImages

Texture = Callable[[np.ndarray, np.ndarray], np.ndarray]

# (amplitude in grey levels, wave vector in rad/m, phase per RGB channel).
_SMOOTH_WAVES = (
    (38.0, (9.0, 3.0), (0.3, 1.9, 4.1)),
    (30.0, (-4.0, 11.0), (2.2, 0.7, 5.3)),
    (22.0, (13.0, -7.0), (1.1, 3.7, 0.2)),
)
# Finer texture for matching tests: wavelengths of about 5-12 px at 2-3 m.
_FINE_WAVES = (
    (34.0, (31.0, 12.0), (0.3, 1.9, 4.1)),
    (28.0, (-17.0, 41.0), (2.2, 0.7, 5.3)),
    (24.0, (47.0, -23.0), (1.1, 3.7, 0.2)),
    (18.0, (-29.0, -53.0), (4.4, 2.6, 1.4)),
)


def waves_texture(waves=_SMOOTH_WAVES) -> Texture:
    """RGB texture ``(x_m, y_m) -> (..., 3)`` floats in [0, 255]: 127.5 + sum of sinusoids."""

    def texture(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        out = np.full(x_m.shape + (3,), 127.5)
        for amp, (kx, ky), phases in waves:
            arg = kx * x_m + ky * y_m
            for c, phi in enumerate(phases):
                out[..., c] += amp * np.sin(arg + phi)
        return out

    return texture


SMOOTH_TEXTURE = waves_texture(_SMOOTH_WAVES)
FINE_TEXTURE = waves_texture(_FINE_WAVES)


def pinhole(f_px: float, height: int, width: int) -> np.ndarray:
    """Intrinsics (px) with the principal point at the image centre."""
    return np.array([[f_px, 0.0, (width - 1) / 2], [0.0, f_px, (height - 1) / 2], [0.0, 0.0, 1.0]])


def pose(rvec_rad=(0.0, 0.0, 0.0), t_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``world_T_cam`` from a Rodrigues vector (rad) and a translation (m)."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec_rad, dtype=np.float64))[0]
    T[:3, 3] = t_m
    return T


def render_plane(
    K_33: np.ndarray,
    world_T_cam: np.ndarray,
    height: int,
    width: int,
    plane_z_m: float,
    texture: Texture = SMOOTH_TEXTURE,
) -> tuple[np.ndarray, np.ndarray]:
    """Render the world plane ``z = plane_z_m`` into one camera.

    Returns the float64 RGB image (H, W, 3) in [0, 255] and the camera's
    z-depth (H, W) in metres (NaN where the ray misses the plane).
    """
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rays_cam = np.linalg.inv(K_33) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])  # z = 1
    R, c = world_T_cam[:3, :3], world_T_cam[:3, 3]
    rays_world = R @ rays_cam
    lam = (plane_z_m - c[2]) / rays_world[2]  # ray parameter = camera z-depth (ray z is 1)
    hit = c[:, None] + lam * rays_world
    image = texture(hit[0], hit[1]).reshape(height, width, 3)
    depth = np.where(lam > 0, lam, np.nan).reshape(height, width)
    return image, depth


# Shared scene: reference camera looks along world +z, the plane is fronto-parallel to it.
H, W, F = 90, 120, 100.0
K = pinhole(F, H, W)
D_TRUE = 2.0
WORLD_T_REF = pose(t_m=(0.0, 0.0, 0.0))
WORLD_T_SRC = pose(rvec_rad=(0.02, -0.03, 0.01), t_m=(0.12, -0.04, 0.05))


def _as_batch(K_33: np.ndarray, src_T_ref_44: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    return (
        torch.as_tensor(K_33, dtype=torch.float64)[None],
        torch.as_tensor(src_T_ref_44, dtype=torch.float64)[None, None],
    )


def _project(K_src: np.ndarray, src_T_ref: np.ndarray, K_ref: np.ndarray, depth_m: float, height: int, width: int):
    """Explicit back-projection of every reference pixel to depth ``depth_m`` and re-projection (px, z)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    X_ref = depth_m * (np.linalg.inv(K_ref) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))
    X_src = src_T_ref[:3, :3] @ X_ref + src_T_ref[:3, 3:4]
    p = K_src @ X_src
    return p[0] / p[2], p[1] / p[2], X_src[2]


class TestPlaneHomographies:
    def test_matches_back_projection_and_reprojection(self) -> None:
        src_T_ref = relative_pose(WORLD_T_REF, WORLD_T_SRC)
        K_src = pinhole(110.0, H, W)
        K_src[0, 2] += 3.0
        depths = np.array([0.7, 2.0, 9.0])
        K_b33, T_bn44 = _as_batch(K, src_T_ref)
        Hm = plane_homographies(K_b33, T_bn44, torch.as_tensor(depths), torch.as_tensor(K_src)[None, None])
        assert Hm.shape == (1, 1, 3, 3, 3)
        v, u = np.mgrid[0:H, 0:W].astype(np.float64)
        pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
        for i, d in enumerate(depths):
            q = Hm[0, 0, i].numpy() @ pix
            u_exp, v_exp, _ = _project(K_src, src_T_ref, K, d, H, W)
            np.testing.assert_allclose(q[0] / q[2], u_exp, atol=1e-9)
            np.testing.assert_allclose(q[1] / q[2], v_exp, atol=1e-9)

    def test_paper_formula_with_shared_K(self) -> None:
        src_T_ref = relative_pose(WORLD_T_REF, WORLD_T_SRC)
        K_b33, T_bn44 = _as_batch(K, src_T_ref)
        Hm = plane_homographies(K_b33, T_bn44, torch.tensor([1.5], dtype=torch.float64))[0, 0, 0].numpy()
        R, t = src_T_ref[:3, :3], src_T_ref[:3, 3:4]
        expected = K @ (R + t @ np.array([[0.0, 0.0, 1.0 / 1.5]])) @ np.linalg.inv(K)
        np.testing.assert_allclose(Hm, expected, atol=1e-12)

    def test_identity_pose_gives_identity(self) -> None:
        K_b33, T_bn44 = _as_batch(K, np.eye(4))
        Hm = plane_homographies(K_b33, T_bn44, torch.tensor([0.5, 3.0, 40.0], dtype=torch.float64))
        np.testing.assert_allclose(Hm[0, 0].numpy(), np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)


@pytest.fixture(scope="module")
def warped():
    """Reference render, plane depths (m), and the source warped through them."""
    ref, ref_depth = render_plane(K, WORLD_T_REF, H, W, D_TRUE)
    src, _ = render_plane(K, WORLD_T_SRC, H, W, D_TRUE)
    np.testing.assert_allclose(ref_depth, D_TRUE)  # the plane is fronto-parallel to the reference
    depths = np.array([D_TRUE / 1.6, D_TRUE / 1.2, D_TRUE, D_TRUE * 1.3, D_TRUE * 2.0])
    src_t = torch.as_tensor(src, dtype=torch.float32).permute(2, 0, 1)[None, None]
    K_b33, T_bn44 = _as_batch(K, relative_pose(WORLD_T_REF, WORLD_T_SRC))
    out, valid = warp_to_planes(src_t, K_b33, T_bn44, torch.as_tensor(depths, dtype=torch.float32))
    return ref, depths, out, valid


class TestWarpToPlanes:
    def test_shapes_and_dtypes(self, warped) -> None:
        _, depths, out, valid = warped
        assert out.shape == (1, 1, len(depths), 3, H, W)
        assert out.dtype == torch.float32
        assert valid.shape == (1, 1, len(depths), H, W)
        assert valid.dtype == torch.bool

    def test_true_plane_reproduces_reference(self, warped) -> None:
        ref, depths, out, valid = warped
        i = int(np.argmin(np.abs(depths - D_TRUE)))
        m = valid[0, 0, i].numpy()
        assert m.mean() > 0.6, "the views should overlap on most of the image"
        diff = np.abs(out[0, 0, i].permute(1, 2, 0).numpy() - ref)[m]
        # Measured with the float32 warp: mean 0.18, p99 0.99, max 5.2 grey levels.
        assert diff.mean() < 0.25, f"mean abs diff {diff.mean():.3f} grey levels through the true plane"
        assert np.percentile(diff, 99) < 1.5 and diff.max() < 7.0

    def test_other_planes_do_not(self, warped) -> None:
        """Even the planes next to the true one (about 1 px of parallax away) differ clearly."""
        ref, depths, out, valid = warped
        for i, d in enumerate(depths):
            if d == D_TRUE:
                continue
            m = valid[0, 0, i].numpy()
            diff = np.abs(out[0, 0, i].permute(1, 2, 0).numpy() - ref)[m]
            assert diff.mean() > 5.0, f"plane {d:.2f} m: mean abs diff only {diff.mean():.2f} grey levels"

    def test_valid_marks_pixels_inside_the_source(self, warped) -> None:
        """Valid: all four bilinear taps in the source; zero where the footprint misses it."""
        _, depths, out, valid = warped
        src_T_ref = relative_pose(WORLD_T_REF, WORLD_T_SRC)
        for i, d in enumerate(depths):
            u, v, z = _project(K, src_T_ref, K, d, H, W)
            inside = (z > 0) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
            misses = (u <= -1) | (u >= W) | (v <= -1) | (v >= H)
            got = valid[0, 0, i].numpy().ravel()
            assert misses.any(), "the test pose should leave part of the reference out of view"
            assert not got[misses].any()
            clear_in = (u > 0.01) & (u < W - 1.01) & (v > 0.01) & (v < H - 1.01)
            assert got[clear_in].all()
            # The float32 warp applies the float64 rule here; allow float32 rounding at the rim.
            assert np.sum(got != inside) <= 3
            out_i = out[0, 0, i].numpy().reshape(3, -1)
            assert np.all(out_i[:, misses] == 0.0)

    @pytest.mark.parametrize(("h", "w"), [(90, 120), (480, 640)])
    def test_opencv_and_grid_paths_agree(self, h: int, w: int) -> None:
        """The CPU's OpenCV warp and the grid_sample path: the same samples (within 2e-4 of the image's range)
        and the same valid pixels but for float rounding at the rim.
        """
        K_hw = pinhole(F * w / W, h, w)
        src, _ = render_plane(K_hw, WORLD_T_SRC, h, w, D_TRUE, FINE_TEXTURE)
        src_t = torch.as_tensor(src / 255.0, dtype=torch.float32).permute(2, 0, 1)[None, None]
        K_b33, T_bn44 = _as_batch(K_hw, relative_pose(WORLD_T_REF, WORLD_T_SRC))
        depths = torch.tensor([0.6, 1.3, 2.0, 3.5, 9.0])
        with torch.inference_mode():
            fast, fast_valid = warp_to_planes(src_t, K_b33, T_bn44, depths)
            assert rgbw_buffer(fast) is not None, "the CPU path outside autograd is OpenCV's"
            grid, grid_valid = _warp_planes_grid(src_t, K_b33, T_bn44, depths, None)
        assert rgbw_buffer(grid) is None
        assert (fast - grid).abs().max() < 2e-4
        assert (fast_valid != grid_valid).sum() <= 2 * len(depths)
        assert 0.5 < fast_valid.float().mean() < 1.0

    def test_float32_sample_positions_match_float64_projection(self) -> None:
        """640x480: a source whose channels are its own pixel coordinates (bilinear sampling of a ramp is
        exact) shows where each sample landed; the float32 warp is within 1e-3 px of the float64
        back-projection (measured: 2e-4 px, the same as the float64 warp before it).
        """
        h, w = 480, 640
        K640 = pinhole(520.0, h, w)
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        src = torch.from_numpy(np.stack([u, v, np.ones_like(u)]))[None, None]
        src_T_ref = relative_pose(WORLD_T_REF, WORLD_T_SRC)
        depths = np.array([0.5, 1.3, 2.0, 7.0, 40.0])
        out, valid = warp_to_planes(src, *_as_batch(K640, src_T_ref), torch.as_tensor(depths, dtype=torch.float32))
        for i, d in enumerate(depths):
            u_exp, v_exp, _ = _project(K640, src_T_ref, K640, d, h, w)
            interior = (
                valid[0, 0, i].numpy().ravel() & (u_exp >= 0) & (u_exp <= w - 1) & (v_exp >= 0) & (v_exp <= h - 1)
            )
            assert interior.mean() > 0.6
            np.testing.assert_allclose(out[0, 0, i, 0].numpy().ravel()[interior], u_exp[interior], rtol=0, atol=1e-3)
            np.testing.assert_allclose(out[0, 0, i, 1].numpy().ravel()[interior], v_exp[interior], rtol=0, atol=1e-3)

    @pytest.mark.parametrize("opencv", [True, False], ids=["opencv", "grid"])
    @pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
    def test_a_16_bit_warp_is_the_float32_warp_rounded_once(self, opencv: bool, dtype: torch.dtype) -> None:
        """320x240, so that OpenCV's warps are cast a plane at a time: the same bits as casting the float32 warp."""
        h, w = 240, 320
        K_hw = pinhole(F * w / W, h, w)
        src, _ = render_plane(K_hw, WORLD_T_SRC, h, w, D_TRUE, FINE_TEXTURE)
        src_t = torch.as_tensor(src / 64.0 - 2.0, dtype=torch.float32).permute(2, 0, 1)[None, None]
        src_t.requires_grad_(not opencv)  # autograd takes the grid path
        K_b33, T_bn44 = _as_batch(K_hw, relative_pose(WORLD_T_REF, WORLD_T_SRC))
        depths = torch.tensor([0.6, 1.3, 2.0, 3.5, 9.0, 20.0])
        w32, v32 = warp_to_planes(src_t, K_b33, T_bn44, depths)
        w16, v16 = warp_to_planes(src_t, K_b33, T_bn44, depths, dtype=dtype)
        assert w16.dtype == dtype and (rgbw_buffer(w16) is not None) == opencv
        assert torch.equal(w16, w32.to(dtype)) and torch.equal(v16, v32)

    @pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16, torch.float16])
    def test_opencv_fourth_channel_is_positive_exactly_where_valid(self, dtype: torch.dtype) -> None:
        """640x480, every plane part-way out of view: the valid mask is the fourth channel's sign, that channel
        is 1 inside and negative where the footprint misses the source, and the rim is the float64 rule's.
        """
        h, w = 480, 640
        K_hw = pinhole(F * w / W, h, w)
        src, _ = render_plane(K_hw, WORLD_T_SRC, h, w, D_TRUE, FINE_TEXTURE)
        src_t = torch.as_tensor(src / 64.0 - 2.0, dtype=torch.float32).permute(2, 0, 1)[None, None]
        src_T_ref = relative_pose(WORLD_T_REF, WORLD_T_SRC)
        depths = np.array([0.6, 1.3, 2.0, 3.5, 9.0])
        out, valid = warp_to_planes(src_t, *_as_batch(K_hw, src_T_ref), torch.as_tensor(depths), dtype=dtype)
        fourth_dhw = rgbw_buffer(out)[0, 0, ..., 3].float()  # type: ignore[index]
        assert torch.equal(valid[0, 0], fourth_dhw > 0)
        for i, d in enumerate(depths):
            u, v, _ = _project(K_hw, src_T_ref, K_hw, d, h, w)
            inside = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
            assert 0 < inside.sum() < inside.size
            clear_in = (u > 0.01) & (u < w - 1.01) & (v > 0.01) & (v < h - 1.01)
            misses = (u <= -1) | (u >= w) | (v <= -1) | (v >= h)
            fourth_p = fourth_dhw[i].numpy().ravel()
            assert np.all(np.abs(fourth_p[clear_in] - 1.0) < 1e-2) and np.all(fourth_p[misses] < -1.0)
            # OpenCV rounds sample positions to 1/32 px: a rim pixel within 1/64 px of the edge may flip.
            near_rim = np.minimum.reduce([np.abs(u), np.abs(u - (w - 1)), np.abs(v), np.abs(v - (h - 1))]) < 1 / 64
            assert np.array_equal(valid[0, 0, i].numpy().ravel()[~near_rim], inside[~near_rim])

    def test_source_behind_is_invalid(self) -> None:
        src = torch.rand(1, 1, 3, 20, 30)
        K20 = pinhole(25.0, 20, 30)
        facing_away = pose(rvec_rad=(0.0, np.pi, 0.0), t_m=(0.0, 0.0, 0.0))
        K_b33, T_bn44 = _as_batch(K20, relative_pose(np.eye(4), facing_away))
        out, valid = warp_to_planes(src, K_b33, T_bn44, torch.tensor([1.0, 4.0]))
        assert not valid.any()
        assert torch.all(out == 0)

    def test_batch_and_neighbours_are_independent(self) -> None:
        """Each (b, n) warp equals the same warp done alone."""
        gen = torch.Generator().manual_seed(0)
        src = torch.rand(2, 3, 3, 18, 24, generator=gen)
        K18 = pinhole(20.0, 18, 24)
        K_b33 = torch.as_tensor(np.stack([K18, K18 * np.array([[1.1], [1.1], [1.0]])]))
        poses = np.stack(
            [
                np.stack([invert_pose(pose((0.0, 0.01 * k, 0.0), (0.05 * (k + 1), 0.02 * b, 0.0))) for k in range(3)])
                for b in range(2)
            ]
        )
        T = torch.as_tensor(poses)
        depths = torch.tensor([0.8, 1.5, 3.0])
        out, valid = warp_to_planes(src, K_b33, T, depths)
        for b in range(2):
            for n in range(3):
                o1, v1 = warp_to_planes(src[b : b + 1, n : n + 1], K_b33[b : b + 1], T[b : b + 1, n : n + 1], depths)
                torch.testing.assert_close(out[b, n], o1[0, 0])
                assert torch.equal(valid[b, n], v1[0, 0])

    def test_outputs_do_not_share_the_threads_scratch_tensors(self) -> None:
        """Two warps of one size in a row (as a neighbour task does): the first's outputs stay as they were."""
        gen = torch.Generator().manual_seed(1)
        src = torch.rand(1, 1, 3, 18, 24, generator=gen)
        K_b33 = torch.as_tensor(pinhole(20.0, 18, 24))[None]
        depths = torch.tensor([0.8, 1.5, 3.0])
        T1 = torch.as_tensor(invert_pose(pose((0.0, 0.01, 0.0), (0.05, 0.0, 0.0))))[None, None]
        T2 = torch.as_tensor(invert_pose(pose((0.0, -0.02, 0.0), (-0.08, 0.03, 0.0))))[None, None]
        out1, valid1 = warp_to_planes(src, K_b33, T1, depths)
        kept = out1.clone(), valid1.clone()
        out2, valid2 = warp_to_planes(src, K_b33, T2, depths)
        assert not torch.equal(out1, out2)
        assert torch.equal(out1, kept[0]) and torch.equal(valid1, kept[1])
        with torch.inference_mode():  # inference tensors are kept apart from the others
            warp_to_planes(src, K_b33, T2, depths)
        again, _ = warp_to_planes(src, K_b33, T1, depths)
        assert torch.equal(again, kept[0])

    def test_rejects_wrong_rank(self) -> None:
        with pytest.raises(ValueError, match="src_bnchw"):
            warp_to_planes(
                torch.zeros(1, 3, 8, 8), torch.eye(3)[None], torch.eye(4)[None, None], torch.tensor([1.0, 2.0])
            )


def _uint8_sources(height: int, width: int, *world_T_srcs: np.ndarray) -> SourceImages:
    """uint8 renders of the fine-textured plane from each source pose, as (1, N) :class:`SourceImages`."""
    K_hw = pinhole(F * width / W, height, width)
    images = [render_plane(K_hw, T, height, width, D_TRUE, FINE_TEXTURE)[0] for T in world_T_srcs]
    u8 = np.clip(np.rint(np.stack(images)), 0, 255).astype(np.uint8)
    return SourceImages.from_images(torch.from_numpy(u8)[None])


class TestWarpImagesToPlanes:
    @pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
    def test_uint8_warp_is_the_normalised_warp_within_a_grey_level(self, dtype: torch.dtype) -> None:
        """640x480, every plane part-way out of view: OpenCV's uint8 samples, normalised through the table, are
        the float32 warp of the normalised image within one grey level (measured: 0.98 at most, 0.25 on
        average, the rounding to whole grey levels); outside the source they are exactly 0, and the valid mask
        adds only samples with less than 1/510 of their footprint outside.
        """
        h, w = 480, 640
        src = _uint8_sources(h, w, WORLD_T_SRC)
        K_b33, T_bn44 = _as_batch(pinhole(F * w / W, h, w), relative_pose(WORLD_T_REF, WORLD_T_SRC))
        depths = torch.tensor([0.6, 1.3, 2.0, 3.5, 9.0])
        fast, fast_valid = warp_images_to_planes(src, K_b33, T_bn44, depths, dtype=dtype)
        assert fast.dtype == dtype and rgbw_buffer(fast) is not None
        ref, ref_valid = warp_to_planes(src.normalised_bn3hw, K_b33, T_bn44, depths)
        err_grey = (fast.float() - ref)[0, 0].abs() * src.std_bn3[0, 0].view(1, 3, 1, 1)
        inside = ref_valid[0, 0].unsqueeze(1).expand_as(err_grey)
        assert 0.3 < inside.float().mean() < 0.95
        assert err_grey[inside].max() <= 1.0 and err_grey[inside].mean() <= 0.3
        fourth_dhw = rgbw_buffer(ref)[0, 0, ..., 3]  # type: ignore[index]
        misses = fourth_dhw == _OUTSIDE
        assert misses.any() and torch.all(fast[0, 0].permute(0, 2, 3, 1)[misses] == 0)
        assert not (ref_valid & ~fast_valid).any()
        added = fast_valid[0, 0] & ~ref_valid[0, 0]
        assert torch.all(fourth_dhw[added] > 1.0 - (1.0 / 510) / _EDGE_TOL_PX)
        assert added.sum() <= 4 * len(depths)

    def test_views_are_normalised_with_their_own_statistics(self) -> None:
        """Two neighbours of different brightness: each (b, n) warp equals the same warp done alone."""
        h, w = 120, 160
        other = pose(rvec_rad=(-0.01, 0.02, 0.0), t_m=(-0.1, 0.03, 0.02))
        src = _uint8_sources(h, w, WORLD_T_SRC, other)
        dim = SourceImages.from_images((src.images_bnhw3.float() * 0.5).to(torch.uint8))
        src = SourceImages(
            torch.cat([src.images_bnhw3[:, :1], dim.images_bnhw3[:, 1:]], dim=1),
            torch.cat([src.mean_bn3[:, :1], dim.mean_bn3[:, 1:]], dim=1),
            torch.cat([src.std_bn3[:, :1], dim.std_bn3[:, 1:]], dim=1),
        )
        K_b33 = torch.as_tensor(pinhole(F * w / W, h, w))[None]
        T = torch.as_tensor(np.stack([relative_pose(WORLD_T_REF, WORLD_T_SRC), relative_pose(WORLD_T_REF, other)]))
        depths = torch.tensor([0.8, 2.0, 5.0])
        both, valid = warp_images_to_planes(src, K_b33, T[None], depths, dtype=torch.bfloat16)
        for n in range(2):
            one, v1 = warp_images_to_planes(
                src.neighbours(slice(n, n + 1)), K_b33, T[None, n : n + 1], depths, dtype=torch.bfloat16
            )
            assert torch.equal(both[0, n], one[0, 0]) and torch.equal(valid[0, n], v1[0, 0])

    def test_a_low_contrast_view_takes_the_float_path(self) -> None:
        """A view with a channel std under 8 grey levels, where a grey level is over 1/8 of the normalised unit:
        the normalised images' bf16 warp, bit for bit (the uint8 path would round by up to 1/std).
        """
        src = _uint8_sources(60, 80, WORLD_T_SRC)
        flat = (src.images_bnhw3.float() * 0.1 + 100).to(torch.uint8)  # std about 3.8 grey levels
        low = SourceImages.from_images(flat)
        assert float(low.std_bn3.min()) < 8.0 <= float(src.std_bn3.min())
        K_b33 = torch.as_tensor(pinhole(F * 80 / W, 60, 80))[None]
        T_bn44 = torch.as_tensor(relative_pose(WORLD_T_REF, WORLD_T_SRC))[None, None]
        depths = torch.tensor([0.8, 2.0, 5.0])
        got, valid = warp_images_to_planes(low, K_b33, T_bn44, depths, dtype=torch.bfloat16)
        want, want_valid = warp_to_planes(low.normalised_bn3hw, K_b33, T_bn44, depths, dtype=torch.bfloat16)
        assert torch.equal(got, want) and torch.equal(valid, want_valid)

    @pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
    def test_falls_back_to_the_normalised_warp(self, dtype: torch.dtype) -> None:
        """float32 samples, or a plane point behind the source camera: the normalised images' warp, bit for bit."""
        src = _uint8_sources(20, 30, WORLD_T_SRC)
        K_b33 = torch.as_tensor(pinhole(25.0, 20, 30))[None]
        depths = torch.tensor([1.0, 4.0])
        facing_away = relative_pose(np.eye(4), pose(rvec_rad=(0.0, np.pi, 0.0)))
        for src_T_ref, behind in ((relative_pose(WORLD_T_REF, WORLD_T_SRC), False), (facing_away, True)):
            T_bn44 = torch.as_tensor(src_T_ref)[None, None]
            if dtype == torch.bfloat16 and not behind:
                continue  # the uint8 path's own case
            got, valid = warp_images_to_planes(src, K_b33, T_bn44, depths, dtype=dtype)
            want, want_valid = warp_to_planes(src.normalised_bn3hw, K_b33, T_bn44, depths, dtype=dtype)
            assert torch.equal(got, want) and torch.equal(valid, want_valid)
            assert behind == (not valid.any())
