"""Training tuples: the left-right flip and the scene scaling keep K and poses consistent with the pixels."""

from __future__ import annotations

import numpy as np
import pytest

from maskmvs_ros.core.geometry.poses import MIRROR_X_44, relative_pose
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.stream.keyframes import KeyframeConfig
from maskmvs_ros.training.samples import FrameStore, TupleSampler, _flip_tuple, _scale_tuple


@pytest.fixture(scope="module")
def store() -> FrameStore:
    """Synthetic frames cropped by 12 columns on the left, so cx is off-centre (a flip must move it)."""
    cfg = SyntheticConfig(width=96, height=72, focal_px=80.0, frames=12, trajectory="sideways", seed=3)
    s = FrameStore(generate_sequence(cfg), 72, 96, "flip")
    s.images, s.depths, s.Ks = s.images[:, :, 12:].copy(), s.depths[:, :, 12:].copy(), s.Ks.copy()
    s.Ks[:, 0, 2] -= 12
    return s


def _reprojection_error(ref_hw3, src_hw3, depth_hw, K_33, src_T_ref_44) -> float:
    """Mean colour difference (0-255) between ref pixels and their GT-depth reprojection in src."""
    h, w = depth_hw.shape
    v, u = np.mgrid[0:h, 0:w]
    rays = np.linalg.inv(K_33) @ np.stack([u.ravel(), v.ravel(), np.ones(h * w)])
    X = src_T_ref_44[:3, :3] @ (rays * depth_hw.ravel()) + src_T_ref_44[:3, 3:4]
    p = K_33 @ X
    us, vs = np.rint(p[0] / p[2]).astype(int), np.rint(p[1] / p[2]).astype(int)
    ok = np.isfinite(depth_hw.ravel()) & (X[2] > 0) & (us >= 0) & (us < w) & (vs >= 0) & (vs < h)
    assert ok.mean() > 0.5
    ref = ref_hw3.reshape(-1, 3)[ok].astype(float)
    return float(np.abs(ref - src_hw3[vs[ok], us[ok]].astype(float)).mean())


def test_flipped_tuple_reprojects_as_well_as_the_original(store: FrameStore) -> None:
    i, j = 5, 8
    images, depth, K, poses = (
        [store.images[i], store.images[j]],
        store.depths[i],
        store.Ks[i],
        [store.poses[i], store.poses[j]],
    )
    plain = _reprojection_error(images[0], images[1], depth, K, relative_pose(poses[0], poses[1]))
    f_images, f_depth, f_K, f_poses = _flip_tuple(images, depth, K, poses)
    flipped = _reprojection_error(f_images[0], f_images[1], f_depth, f_K, relative_pose(f_poses[0], f_poses[1]))
    # Flipping the pixels but keeping the poses is wrong, and reprojection says so.
    wrong = _reprojection_error(f_images[0], f_images[1], f_depth, f_K, relative_pose(poses[0], poses[1]))
    assert flipped < plain * 1.3 + 2.0
    assert wrong > 2.0 * flipped
    np.testing.assert_array_equal(f_images[0], images[0][:, ::-1])
    assert f_K[0, 2] == pytest.approx(83 - K[0, 2]) and abs(f_K[0, 2] - K[0, 2]) > 10
    assert np.linalg.det(relative_pose(f_poses[0], f_poses[1])[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(f_poses[0], poses[0] @ MIRROR_X_44)


def test_flipped_tuple_negates_the_skew() -> None:
    """A pixel ``u = fx x / z + s y / z + cx`` of the mirrored camera (x -> -x) is at ``W - 1 - u``."""
    K = np.array([[100.0, 4.0, 30.0], [0.0, 90.0, 20.0], [0.0, 0.0, 1.0]])
    image, depth = np.zeros((40, 64, 3), np.uint8), np.ones((40, 64), np.float32)
    _, _, f_K, _ = _flip_tuple([image], depth, K, [np.eye(4)])
    X = np.array([0.3, -0.2, 2.0])
    u, v = (K @ X)[:2] / X[2]
    fu, fv = (f_K @ (X * [-1.0, 1.0, 1.0]))[:2] / X[2]
    assert fu == pytest.approx(63 - u) and fv == pytest.approx(v)


def test_sampler_flip_probability(store: FrameStore) -> None:
    never = TupleSampler([store], [1.0], 2, jitter=0.0, flip=0.0, seed=1).batch(6)
    always = TupleSampler([store], [1.0], 2, jitter=0.0, flip=1.0, seed=1).batch(6)
    # Same draws, so every flipped depth map is the mirror of the unflipped one.
    np.testing.assert_array_equal(always.depth_b1hw.numpy(), never.depth_b1hw.numpy()[..., ::-1])
    np.testing.assert_allclose(always.K_b33[:, 0, 2].numpy(), 83 - never.K_b33[:, 0, 2].numpy())
    np.testing.assert_allclose(always.ref_b3hw.numpy(), never.ref_b3hw.numpy()[..., ::-1], atol=1e-5)


def test_scaled_tuple_reprojects_as_well_as_the_original(store: FrameStore) -> None:
    i, j = 2, 11  # far apart, so a wrong scale shows
    images, depth, K, poses = (
        [store.images[i], store.images[j]],
        store.depths[i],
        store.Ks[i],
        [store.poses[i], store.poses[j]],
    )
    plain = _reprojection_error(images[0], images[1], depth, K, relative_pose(poses[0], poses[1]))
    s_depth, s_poses = _scale_tuple(depth, poses, 0.5)
    scaled = _reprojection_error(images[0], images[1], s_depth, K, relative_pose(s_poses[0], s_poses[1]))
    # Scaling the depths but keeping the camera positions is wrong, and reprojection says so.
    wrong = _reprojection_error(images[0], images[1], s_depth, K, relative_pose(poses[0], poses[1]))
    assert scaled == pytest.approx(plain, rel=1e-6)  # every pixel lands where it did
    assert wrong > 2.0 * scaled
    np.testing.assert_allclose(s_depth, depth * 0.5, rtol=1e-6)
    np.testing.assert_allclose(s_poses[1][:3, :3], poses[1][:3, :3])
    assert s_depth.dtype == np.float32


def test_sampler_scale_range(store: FrameStore) -> None:
    ratios = []
    for seed in range(8):  # the scale is drawn after the tuple, so a first tuple matches its unscaled twin
        plain = TupleSampler([store], [1.0], 2, jitter=0.0, seed=seed).batch(1)
        scaled = TupleSampler([store], [1.0], 2, jitter=0.0, scale_range=(0.5, 2.0), seed=seed).batch(1)
        ratio = float(np.nanmedian((scaled.depth_b1hw / plain.depth_b1hw).numpy()))
        # The neighbour positions scale with the depths; the images are untouched.
        np.testing.assert_allclose(
            scaled.src_T_ref_bn44[..., :3, 3].numpy(),
            plain.src_T_ref_bn44[..., :3, 3].numpy() * ratio,
            rtol=1e-5,
            atol=1e-9,
        )
        np.testing.assert_array_equal(scaled.ref_b3hw.numpy(), plain.ref_b3hw.numpy())
        ratios.append(ratio)
    assert min(ratios) >= 0.5 - 1e-6 and max(ratios) <= 2.0 + 1e-6 and np.ptp(ratios) > 0.3, ratios


def test_a_store_scale_range_overrides_the_sampler_range(store: FrameStore) -> None:
    store.scale_range = (1.0, 1.0)
    try:
        kept = TupleSampler([store], [1.0], 2, jitter=0.0, scale_range=(0.5, 2.0), seed=4).batch(4)
    finally:
        store.scale_range = None
    plain = TupleSampler([store], [1.0], 2, jitter=0.0, seed=4).batch(4)
    np.testing.assert_array_equal(kept.depth_b1hw.numpy(), plain.depth_b1hw.numpy())


@pytest.fixture(scope="module")
def handheld() -> FrameStore:
    """A 30-frame handheld sequence at 10 Hz: baselines from a few cm to beyond the 0.15 m optimum."""
    cfg = SyntheticConfig(width=80, height=64, frames=30, seed=1000)
    return FrameStore(generate_sequence(cfg), 64, 80, "handheld")


def _baselines_and_scales(sampler: TupleSampler, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per tuple: the neighbours' baselines in the (scaled) tuple, m, and the tuple's scale factor."""
    base, scale = [], []
    for _ in range(n):
        store, i, idx, drawn = sampler._tuple()
        f = drawn if drawn is not None else sampler._scale(store)
        base += [f * float(np.linalg.norm(relative_pose(store.poses[i], store.poses[j])[:3, 3])) for j in idx]
        scale += [f] * len(idx)
    return np.array(base), np.array(scale)


def test_metric_baselines_hold_in_metres_at_every_scale(handheld: FrameStore) -> None:
    kw = {"jitter": 0.0, "scale_range": (0.6, 1.6), "seed": 7}
    scaled_b, scaled_f = _baselines_and_scales(TupleSampler([handheld], [1.0], 2, **kw), 300)
    metric_b, metric_f = _baselines_and_scales(TupleSampler([handheld], [1.0], 2, metric_baselines=True, **kw), 300)
    big, small = scaled_f > 1.3, scaled_f < 0.77
    # Chosen in the unscaled scene, the baseline follows the scale factor ...
    assert np.median(scaled_b[big]) > 1.6 * np.median(scaled_b[small])
    # ... chosen in the scaled scene it stays near the 0.15 m optimum whatever the factor.
    big, small = metric_f > 1.3, metric_f < 0.77
    assert np.median(metric_b[big]) == pytest.approx(np.median(metric_b[small]), rel=0.15)
    assert np.median(metric_b) == pytest.approx(0.15, rel=0.15)
    assert metric_f.min() >= 0.6 - 1e-9 and metric_f.max() <= 1.6 + 1e-9


def test_metric_baselines_change_nothing_without_scale_augmentation(handheld: FrameStore) -> None:
    plain = TupleSampler([handheld], [1.0], 2, jitter=0.0, seed=5).batch(6)
    metric = TupleSampler([handheld], [1.0], 2, jitter=0.0, seed=5, metric_baselines=True).batch(6)
    np.testing.assert_array_equal(metric.src_T_ref_bn44.numpy(), plain.src_T_ref_bn44.numpy())
    np.testing.assert_array_equal(metric.ref_b3hw.numpy(), plain.ref_b3hw.numpy())


def test_metric_baselines_scale_depth_relative_baselines_with_the_scene(handheld: FrameStore) -> None:
    """With ``baseline_depth_m`` the node's baselines follow the scaled scene's median depth, and so must training's."""
    kf = KeyframeConfig(baseline_depth_m=2.0)
    kw = {"jitter": 0.0, "scale_range": (0.6, 1.6), "seed": 7, "keyframes": kf, "median_depth_m": 2.0}
    base, f = _baselines_and_scales(TupleSampler([handheld], [1.0], 2, metric_baselines=True, **kw), 300)
    # At median depth 2 m times f, the node's baselines are 0.15 f m: the ratio to f stays put.
    big, small = f > 1.3, f < 0.77
    assert np.median(base[big] / f[big]) == pytest.approx(np.median(base[small] / f[small]), rel=0.15)
