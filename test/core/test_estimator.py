"""The one depth estimator: input checks, resizing, mirroring, and depth of an analytic textured plane."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from geometry.test_warp import FINE_TEXTURE, pinhole, pose, render_plane

from maskmvs_ros.core.estimator import DepthEstimator, mirror_view, resize_view
from maskmvs_ros.core.estimator_config import EstimatorConfig, Method, ModelConfig, PhotoCost
from maskmvs_ros.core.geometry.poses import MIRROR_X_44
from maskmvs_ros.core.images import image_stats, normalise_images
from maskmvs_ros.core.model import MaskMVSModel, save_weights
from maskmvs_ros.core.planes import inverse_depth_planes, log_depth_planes
from maskmvs_ros.errors import EstimatorError, WeightsError
from maskmvs_ros.types import PosedImage

H, W = 96, 128
K = pinhole(100.0, H, W)
D_TRUE = 2.3  # m, between two of the inverse-depth planes below
PLANE_ARGS = {"plane_min_depth_m": 0.5, "plane_max_depth_m": 10.0, "num_planes": 16}
INV_SPACING = (1 / 0.5 - 1 / 10.0) / 15  # 1/m between neighbouring planes


def _view(world_T_cam: np.ndarray, h: int = H, w: int = W, f: float = 100.0, stamp_ns: int = 0) -> PosedImage:
    K_33 = pinhole(f, h, w)
    image, _ = render_plane(K_33, world_T_cam, h, w, D_TRUE, FINE_TEXTURE)
    return PosedImage(np.clip(np.round(image), 0, 255).astype(np.uint8), K_33, world_T_cam, stamp_ns)


@pytest.fixture(scope="module")
def scene() -> tuple[PosedImage, list[PosedImage]]:
    """Reference facing the plane z = 2.3 m; two neighbours with about 10 cm baselines."""
    ref = _view(pose())
    neighbours = [
        _view(pose((0.01, -0.02, 0.0), (0.10, 0.02, 0.0))),
        _view(pose((-0.01, 0.015, 0.01), (-0.08, -0.06, 0.03))),
    ]
    return ref, neighbours


def _planesweep(cost: PhotoCost = PhotoCost.ZNCC, **kw) -> DepthEstimator:
    cfg = EstimatorConfig(method=Method.PLANESWEEP, device="cpu", height=H, width=W, cost=cost, **PLANE_ARGS, **kw)
    return DepthEstimator.from_config(cfg)


class TestPlaneSweepOnAnalyticPlane:
    @pytest.mark.parametrize("cost", [PhotoCost.ZNCC, PhotoCost.SAD])
    def test_recovers_plane_depth(self, scene, cost: PhotoCost) -> None:
        ref, neighbours = scene
        est = _planesweep(cost)
        out = est.estimate(ref, neighbours)
        assert out.depth_hw.shape == (H, W) and out.depth_hw.dtype == np.float32
        err_inv = np.abs(1.0 / out.depth_hw - 1.0 / D_TRUE)
        share = float(np.mean(err_inv <= INV_SPACING))
        assert share >= 0.95, f"{cost.value}: only {share:.1%} of pixels within one plane spacing"
        # Sub-plane refinement should do better than the plane grid on most pixels.
        assert float(np.median(err_inv)) < INV_SPACING / 3
        assert np.all(np.isfinite(out.depth_hw))
        np.testing.assert_allclose(out.planes_m, inverse_depth_planes(0.5, 10.0, 16))
        assert out.masks_dhw.shape == (16, H, W) and out.confidence_hw.shape == (H, W)
        assert np.all((out.confidence_hw >= 0) & (out.confidence_hw <= 1))

    def test_masks_switch_at_the_true_depth(self, scene) -> None:
        ref, neighbours = scene
        out = _planesweep().estimate(ref, neighbours)
        planes = out.planes_m
        inner = (slice(10, -10), slice(10, -10))
        near = out.masks_dhw[planes < D_TRUE * 0.8][(slice(None),) + inner]
        far = out.masks_dhw[planes > D_TRUE * 1.25][(slice(None),) + inner]
        assert np.median(near) < 0.1 and np.median(far) > 0.9

    def test_input_resolution_is_resized_and_K_scaled(self, scene) -> None:
        """Views rendered at twice the network resolution give the same depth and the network's K."""
        ref2 = _view(pose(), 2 * H, 2 * W, f=200.0)
        nb2 = [_view(n.world_T_cam, 2 * H, 2 * W, f=200.0) for n in scene[1]]
        out = _planesweep().estimate(ref2, nb2)
        assert out.depth_hw.shape == (H, W)
        np.testing.assert_allclose(out.K_33, K, atol=1e-9)
        assert np.mean(np.abs(1.0 / out.depth_hw - 1.0 / D_TRUE) <= INV_SPACING) >= 0.95

    def test_describe(self) -> None:
        text = _planesweep().describe()
        assert "method=planesweep" in text and "resolution=128x96" in text and "planes[16]" in text
        defaults = (
            " scale_fit=1.6 scale_fit_cells=6x8 scale_fit_prior_px=50 scale_fit_gain_ref=0.1 scale_fit_local=9px/0.03"
            " scale_fit_min_gain=0.04 "
        )
        assert defaults in text
        per_frame = _planesweep(
            scale_fit=2.0,
            scale_fit_rows=1,
            scale_fit_cols=1,
            scale_fit_prior_px=20.0,
            scale_fit_window=0,
            scale_fit_min_gain=0.02,
            scale_fit_gain_ref=0.0,
        )
        assert per_frame.scale_fit is not None and per_frame.scale_fit.per_frame
        session_16 = (
            " scale_fit=2 scale_fit_cells=1x1 scale_fit_prior_px=20 scale_fit_gain_ref=0 scale_fit_local=off"
            " scale_fit_min_gain=0.02 "
        )
        assert session_16 in per_frame.describe()
        local = _planesweep(scale_fit_window=15, scale_fit_contrast_floor=0.1)
        assert local.scale_fit is not None and (local.scale_fit.window, local.scale_fit.contrast_floor) == (15, 0.1)
        assert " scale_fit_local=15px/0.1 " in local.describe()
        assert " scale_fit=off " in _planesweep(scale_fit=0).describe()


@pytest.fixture(scope="module")
def est() -> DepthEstimator:
    """A plane-sweep estimator at 128x96 px."""
    return _planesweep()


class TestBadCalls:
    def test_zero_neighbours(self, est, scene) -> None:
        with pytest.raises(EstimatorError, match="neighbours: need at least 1 neighbour view, got 0"):
            est.estimate(scene[0], [])

    @pytest.mark.parametrize("where", ["ref", "neighbours[1]"])
    def test_non_finite_pose(self, est, scene, where: str) -> None:
        ref, neighbours = scene
        bad_pose = neighbours[1].world_T_cam.copy()
        bad_pose[0, 3] = np.nan
        if where == "ref":
            ref = dataclasses.replace(ref, world_T_cam=bad_pose)
        else:
            neighbours = [neighbours[0], dataclasses.replace(neighbours[1], world_T_cam=bad_pose)]
        with pytest.raises(EstimatorError, match=re.escape(f"{where}.world_T_cam: pose is not finite")):
            est.estimate(ref, neighbours)

    def test_image_K_size_mismatch(self, est, scene) -> None:
        """K of a 640x480 camera with an image downsampled to 320x240."""
        ref, neighbours = scene
        small = dataclasses.replace(ref, image_hw3=np.zeros((240, 320, 3), np.uint8), K_33=pinhole(500.0, 480, 640))
        with pytest.raises(EstimatorError, match=r"^ref: K principal point \(319.5, 239.5\) px .* 320x240 image"):
            est.estimate(small, neighbours)
        big = dataclasses.replace(
            neighbours[0], image_hw3=np.zeros((480, 640, 3), np.uint8), K_33=pinhole(250.0, 240, 320)
        )
        with pytest.raises(EstimatorError, match=r"^neighbours\[0\]: K principal point"):
            est.estimate(ref, [big])

    @pytest.mark.parametrize(
        ("image", "match"),
        [
            (
                np.zeros((H, W), np.uint8),
                r"ref.image_hw3: expected a non-empty \(H, W, 3\) image, got shape \(96, 128\)",
            ),
            (np.zeros((H, W, 4), np.uint8), r"got shape \(96, 128, 4\)"),
            (np.zeros((H, W, 3), np.float32), "image_hw3: expected uint8"),
        ],
    )
    def test_bad_image(self, est, scene, image: np.ndarray, match: str) -> None:
        with pytest.raises(EstimatorError, match=match):
            est.estimate(dataclasses.replace(scene[0], image_hw3=image), scene[1])

    def test_bad_K(self, est, scene) -> None:
        K_bad = K.copy()
        K_bad[1, 1] = 0.0
        with pytest.raises(EstimatorError, match=r"^neighbours\[0\].K_33: focal lengths must be positive"):
            est.estimate(scene[0], [dataclasses.replace(scene[1][0], K_33=K_bad)])

    def test_missing_weights(self, tmp_path: Path) -> None:
        with pytest.raises(WeightsError, match="does not exist"):
            DepthEstimator.from_config(EstimatorConfig(weights=str(tmp_path / "none.safetensors"), device="cpu"))


class TestMaskMVSMethod:
    def test_runs_from_a_weights_file(self, scene, tmp_path: Path) -> None:
        """Untrained weights: the call path, shapes and the depth clamp, not accuracy."""
        p = _tiny_weights(tmp_path)
        est = DepthEstimator.from_config(EstimatorConfig(weights=str(p), device="cpu"))
        assert (est.height, est.width) == (48, 64) and est.name == "maskmvs"
        out = est.estimate(scene[0], scene[1])
        assert out.depth_hw.shape == (48, 64) and out.masks_dhw.shape == (4, 48, 64)
        assert np.all(np.isfinite(out.depth_hw))
        assert np.all((out.depth_hw >= 0.2) & (out.depth_hw <= 20.0))
        assert np.all((out.masks_dhw >= 0) & (out.masks_dhw <= 1))
        np.testing.assert_allclose(out.K_33, pinhole(50.0, 48, 64), atol=1e-9)


def _tiny_weights(tmp_path: Path, planes_m: tuple[float, ...] = (0.8, 1.5, 3.0, 6.0), plane_set: str = "paper") -> Path:
    """Untrained width-0.125 weights at 64x48 with four planes (seeded)."""
    torch.manual_seed(0)
    cfg = ModelConfig(
        planes_m=list(planes_m),
        plane_set=plane_set,
        masknet_width=0.125,
        dispnet_width=0.125,
        height=48,
        width=64,
        min_depth_m=0.2,
        max_depth_m=20.0,
    )
    return save_weights(tmp_path / "w.safetensors", MaskMVSModel(cfg))


@pytest.mark.parametrize(
    ("planes_m", "plane_set", "spacing"),
    [
        ((0.8, 1.6, 3.2, 6.4), "log", log_depth_planes),
        ((0.8, 1.6, 3.2, 6.4), "config/planes/mine.yaml", log_depth_planes),  # the planes decide, not the name
        ((0.8, 1.5, 3.0, 6.0), "paper", inverse_depth_planes),
    ],
)
def test_adaptive_planes_start_with_the_weights_spacing(tmp_path: Path, planes_m, plane_set: str, spacing) -> None:
    """``adaptive`` starts uniform in log depth for weights whose planes are, else uniform in inverse depth."""
    w = str(_tiny_weights(tmp_path, planes_m, plane_set))
    est = DepthEstimator.from_config(EstimatorConfig(weights=w, device="cpu", planes="adaptive", **PLANE_ARGS))
    lo, hi = PLANE_ARGS["plane_min_depth_m"], PLANE_ARGS["plane_max_depth_m"]
    np.testing.assert_allclose(est.planes_m, spacing(lo, hi, 4))
    auto = DepthEstimator.from_config(EstimatorConfig(weights=w, device="cpu", planes="auto", **PLANE_ARGS))
    np.testing.assert_array_equal(auto.planes_m, planes_m)


def test_inverse_and_log_planes_are_what_they_say_whatever_the_weights(tmp_path: Path) -> None:
    w = str(_tiny_weights(tmp_path, (0.8, 1.6, 3.2, 6.4), "log"))
    lo, hi = PLANE_ARGS["plane_min_depth_m"], PLANE_ARGS["plane_max_depth_m"]
    for name, fixed in (("inverse", inverse_depth_planes), ("log", log_depth_planes)):
        est = DepthEstimator.from_config(EstimatorConfig(weights=w, device="cpu", planes=name, **PLANE_ARGS))
        np.testing.assert_allclose(est.planes_m, fixed(lo, hi, 4))


def _project(view: PosedImage, X_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (2, P) and depths (P,) in m of world points (3, P) in ``view``."""
    cam_T_world = np.linalg.inv(view.world_T_cam)
    X_c = cam_T_world[:3, :3] @ X_w + cam_T_world[:3, 3:]
    uvw = view.K_33 @ X_c
    return uvw[:2] / uvw[2], X_c[2]


class TestMirror:
    def test_a_mirrored_world_point_lands_on_the_mirrored_pixel_at_the_same_depth(self) -> None:
        """A skewed K, an off-centre principal point and a turned, moved camera."""
        K_33 = np.array([[210.0, 3.5, 70.0], [0.0, 205.0, 44.0], [0.0, 0.0, 1.0]])
        view = PosedImage(np.zeros((96, 128, 3), np.uint8), K_33, pose((0.2, -0.3, 0.1), (0.4, -0.2, 1.1)))
        rng = np.random.default_rng(0)
        X_w = view.world_T_cam[:3, :3] @ (rng.uniform(-1, 1, (3, 50)) + [[0], [0], [3]]) + view.world_T_cam[:3, 3:]
        uv, z = _project(view, X_w)
        m = mirror_view(view)
        uv_m, z_m = _project(m, MIRROR_X_44[:3, :3] @ X_w)  # the mirrored world
        np.testing.assert_allclose(uv_m[0], 127 - uv[0], atol=1e-9)
        np.testing.assert_allclose(uv_m[1], uv[1], atol=1e-9)
        np.testing.assert_allclose(z_m, z, atol=1e-12)
        assert np.array_equal(m.image_hw3, view.image_hw3[:, ::-1]) and m.image_hw3.flags.c_contiguous
        assert np.linalg.det(m.world_T_cam[:3, :3]) > 0  # a proper pose
        twice = mirror_view(m)
        np.testing.assert_allclose(twice.K_33, K_33)
        np.testing.assert_allclose(twice.world_T_cam, view.world_T_cam, atol=1e-15)

    def test_mirrored_views_give_the_mirrored_depth_of_a_slanted_plane(self) -> None:
        """The plane sweep on the mirrored views (a turned reference: a slanted plane) gives the original
        depth map flipped; flipping the images alone (poses and K kept) does not.
        """
        ref = _view(pose((0.12, -0.15, 0.0)))
        neighbours = [
            _view(pose((0.13, -0.13, 0.0), (0.12, 0.0, 0.0))),
            _view(pose((0.1, -0.16, 0.0), (-0.1, 0.05, 0.0))),
        ]
        est = _planesweep(scale_fit=0)
        depth = est.estimate(ref, neighbours).depth_hw
        mirrored = est.estimate(mirror_view(ref), [mirror_view(n) for n in neighbours]).depth_hw[:, ::-1]
        inner = (slice(8, -8), slice(8, -8))
        rel = np.abs(mirrored - depth)[inner] / depth[inner]
        assert float(np.median(rel)) < 0.01, float(np.median(rel))

        def flip_image(v: PosedImage) -> PosedImage:
            return dataclasses.replace(v, image_hw3=np.ascontiguousarray(v.image_hw3[:, ::-1]))

        wrong = est.estimate(flip_image(ref), [flip_image(n) for n in neighbours]).depth_hw[:, ::-1]
        assert float(np.median(np.abs(wrong - depth)[inner] / depth[inner])) > 0.05

    @pytest.mark.parametrize("thread_mode", ["neighbours", "ops"])
    def test_test_time_flip_averages_with_the_mirrored_estimate(self, scene, tmp_path: Path, thread_mode: str) -> None:
        """``test_time_flip``: inverse depth, masks and confidence are the means of the two passes."""
        cfg = EstimatorConfig(
            weights=str(_tiny_weights(tmp_path)), device="cpu", scale_fit=0, thread_mode=thread_mode, threads=2
        )
        plain = DepthEstimator.from_config(cfg)
        both = DepthEstimator.from_config(dataclasses.replace(cfg, test_time_flip=True))
        assert "test_time_flip=on" in both.describe() and "test_time_flip=off" in plain.describe()
        ref, neighbours = scene
        a = plain.estimate(ref, neighbours)
        b = plain.estimate(mirror_view(ref), [mirror_view(n) for n in neighbours])
        out = both.estimate(ref, neighbours)
        np.testing.assert_allclose(out.inv_depth_hw, 0.5 * (a.inv_depth_hw + b.inv_depth_hw[:, ::-1]), rtol=1e-5)
        np.testing.assert_allclose(out.masks_dhw, 0.5 * (a.masks_dhw + b.masks_dhw[:, :, ::-1]), atol=1e-6)
        np.testing.assert_allclose(out.confidence_hw, 0.5 * (a.confidence_hw + b.confidence_hw[:, ::-1]), atol=1e-6)
        assert not np.allclose(out.inv_depth_hw, a.inv_depth_hw, rtol=1e-3)  # the mirrored pass differs
        np.testing.assert_allclose(out.depth_hw, 1.0 / out.inv_depth_hw, rtol=1e-5)

    def test_the_plane_sweep_takes_the_option_too(self) -> None:
        assert _planesweep(test_time_flip=True).test_time_flip and not _planesweep().test_time_flip


class TestHelpers:
    def test_inputs_normalise_each_view_with_its_own_statistics(self, est, scene) -> None:
        """The reference, normalised, and the neighbours' uint8 images with their own statistics, each view
        brightened differently so that a view normalised with another's statistics shows.
        """
        ref, neighbours = scene
        views = [
            dataclasses.replace(v, image_hw3=(v.image_hw3 // (k + 1)).astype(np.uint8))
            for k, v in enumerate([ref, *neighbours])
        ]
        ref_b3hw, src, K_b33, K_src, T = est.inputs(views[0], views[1:])
        u8 = [torch.from_numpy(v.image_hw3)[None] for v in views]
        assert torch.equal(ref_b3hw, normalise_images(u8[0]))
        assert src.images_bnhw3.shape == (1, 2, H, W, 3)
        for n in range(2):
            mean, std = image_stats(u8[n + 1])
            assert torch.equal(src.images_bnhw3[0, n], u8[n + 1][0])
            assert torch.equal(src.mean_bn3[0, n], mean[0]) and torch.equal(src.std_bn3[0, n], std[0])
            assert torch.equal(src.normalised_bn3hw[0, n], normalise_images(u8[n + 1])[0])
        assert K_b33.shape == (1, 3, 3) and K_src.shape == (1, 2, 3, 3) and T.shape == (1, 2, 4, 4)

    def test_resize_view(self) -> None:
        view = PosedImage(np.zeros((480, 640, 3), np.uint8), pinhole(500.0, 480, 640), np.eye(4), 5)
        small = resize_view(view, 240, 320)
        assert small.image_hw3.shape == (240, 320, 3) and small.stamp_ns == 5
        np.testing.assert_allclose(small.K_33, pinhole(250.0, 240, 320))
        assert resize_view(view, 480, 640) is view
