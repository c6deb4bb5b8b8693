"""The photometric scale fit, per frame and per cell, on exact two-view scenes: a textured plane seen by two cameras."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from maskmvs_ros.core import scale_fit
from maskmvs_ros.core.estimator_config import EstimatorConfig
from maskmvs_ros.core.scale_fit import (
    ScaleFit,
    _curve_minima,
    _fit,
    _gain_from,
    _textured_pixels,
    box_mean,
    local_normalise,
    photometric_scale,
    photometric_scale_map,
)
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.stream.params import load_params_file, validate_params

H, W = 128, 160
K = np.array([[140.0, 0.5, 79.0], [0.0, 135.0, 62.0], [0.0, 0.0, 1.0]])


def _rot(rx: float, ry: float, rz: float) -> np.ndarray:
    return cv2.Rodrigues(np.array([rx, ry, rz]))[0]


def _texture(seed: int, sigma: float = 1.2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.standard_normal((H, W)).astype(np.float32), (0, 0), sigma)
    return (t - t.mean()) / t.std()


def _scene(seed: int = 0, K_src: np.ndarray = K, textured: bool = True):
    """Reference image, one neighbour rendered through the plane ``n . X = d`` (ref frame), its depth map."""
    n, d = np.array([0.15, -0.1, 1.0]), 2.0
    n = n / np.linalg.norm(n)
    R, t = _rot(0.02, -0.04, 0.01), np.array([0.16, 0.03, 0.02])  # src_T_ref
    ref = _texture(seed) if textured else np.zeros((H, W), np.float32)
    Hmat = K_src @ (R + np.outer(t, n) / d) @ np.linalg.inv(K)  # ref pixels -> src pixels
    src = cv2.warpPerspective(ref, Hmat, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    ys, xs = np.mgrid[0:H, 0:W]
    rays = np.linalg.inv(K) @ np.stack([xs.ravel(), ys.ravel(), np.ones(H * W)])
    depth = (d / (n @ rays)).reshape(H, W)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    as_t = torch.from_numpy
    return (
        as_t(np.repeat(ref[None], 3, 0))[None],
        as_t(np.repeat(src[None], 3, 0))[None, None],
        as_t(K)[None],
        as_t(K_src)[None, None],
        as_t(T)[None, None],
        as_t(1.0 / depth).float()[None, None],
    )


@pytest.mark.parametrize("wrong", [1.0, 1.25, 0.8, 1.45])
def test_the_fit_undoes_a_wrong_scale(wrong: float) -> None:
    ref, src, K_b, K_src, T, inv = _scene()
    scale, curve = photometric_scale(ref, src, K_b, K_src, T, inv / wrong, ScaleFit(1.6))
    assert curve.shape == (1, ScaleFit(1.6).steps)
    if wrong == 1.0:
        assert float(scale) == 1.0  # the minimum is at 1: nothing to fit
    else:
        assert float(scale) * wrong == pytest.approx(1.0, abs=0.015)


def test_the_neighbours_own_intrinsics_are_used() -> None:
    K_src = np.array([[120.0, 0.0, 84.0], [0.0, 125.0, 60.0], [0.0, 0.0, 1.0]])
    ref, src, K_b, K_src_t, T, inv = _scene(seed=1, K_src=K_src)
    scale, _ = photometric_scale(ref, src, K_b, K_src_t, T, inv / 1.2, ScaleFit(1.6))
    assert float(scale) * 1.2 == pytest.approx(1.0, abs=0.015)
    wrong_k, _ = photometric_scale(ref, src, K_b, K_b[:, None], T, inv / 1.2, ScaleFit(1.6))
    assert abs(float(wrong_k) * 1.2 - 1.0) > 0.015  # the reference's K in its place misplaces every pixel


@pytest.mark.parametrize("window", [9, 0])
def test_no_texture_or_a_scale_beyond_the_range_keeps_1(window: int) -> None:
    ref, src, K_b, K_src, T, inv = _scene(textured=False)
    assert float(photometric_scale(ref, src, K_b, K_src, T, inv / 1.3, ScaleFit(1.6, window=window))[0]) == 1.0
    ref, src, K_b, K_src, T, inv = _scene()
    # Beyond the grid the error curve is a plateau with dips of 2-3% (the locally normalised one here too):
    # the 4% gain keeps them from counting as a fit.
    assert float(photometric_scale(ref, src, K_b, K_src, T, inv / 2.5, ScaleFit(1.6, window=window))[0]) == 1.0
    loose = float(photometric_scale(ref, src, K_b, K_src, T, inv / 2.5, ScaleFit(1.6, window=window, min_gain=0.02))[0])
    if window:
        assert loose > 1.2  # with session 16's 2% the dip counts, and moves depth further from the truth
    else:
        assert loose == 1.0
    wide = float(photometric_scale(ref, src, K_b, K_src, T, inv / 2.5, ScaleFit(3.0, window=window))[0])
    assert wide * 2.5 == pytest.approx(1.0, abs=0.02)


def _exposed(image: torch.Tensor, gain: float, offset: float, ramp: float) -> torch.Tensor:
    """An image (..., H, W) with another exposure: ``gain * image + offset`` plus a left-to-right ramp (vignetting)."""
    return image * gain + offset + ramp * torch.linspace(0.0, 1.0, W)


@pytest.mark.parametrize("exposed", ["neighbour", "reference"])
@pytest.mark.parametrize(("gain", "offset", "ramp"), [(1.0, 0.0, 2.0), (1.5, 1.0, 2.0), (0.6, -1.0, 1.5)])
def test_the_local_normalisation_ignores_an_exposure_change(
    gain: float, offset: float, ramp: float, exposed: str
) -> None:
    ref, src, K_b, K_src, T, inv = _scene()
    if exposed == "neighbour":
        src = _exposed(src, gain, offset, ramp)
    else:
        ref = _exposed(ref, gain, offset, ramp)
    for wrong in (1.0, 1.25, 0.8):
        scale, _ = photometric_scale(ref, src, K_b, K_src, T, inv / wrong, ScaleFit(1.6))
        assert float(scale) * wrong == pytest.approx(1.0, abs=0.015)
    factor = photometric_scale_map(ref, src, K_b, K_src, T, inv / 1.25, ScaleFit(1.6)) * 1.25
    assert float(factor.min()) > 0.98 and float(factor.max()) < 1.02


def test_without_the_local_normalisation_an_exposure_change_biases_the_fit() -> None:
    ref, src, K_b, K_src, T, inv = _scene()
    ramped = _exposed(src, 1.0, 0.0, 2.0)
    unseen = ScaleFit(1.6, window=0, min_gain=0.02)  # session 16's fit
    assert float(photometric_scale(ref, ramped, K_b, K_src, T, inv, unseen)[0]) > 1.08  # right depth read 8% off
    factor = photometric_scale_map(ref, ramped, K_b, K_src, T, inv, unseen)
    assert float(factor.max()) > 1.15  # and some cells far more
    both = _exposed(src, 1.5, 1.0, 2.0)  # a wrong depth is not corrected
    assert float(photometric_scale(ref, both, K_b, K_src, T, inv / 1.25, unseen)[0]) * 1.25 > 1.2
    ref_both = _exposed(ref, 1.5, 1.0, 2.0)  # nor with the reference's exposure changed instead
    assert float(photometric_scale(ref_both, src, K_b, K_src, T, inv / 1.25, unseen)[0]) * 1.25 > 1.2


def test_the_window_and_the_floor_reach_the_error() -> None:
    ref, src, K_b, K_src, T, inv = _scene()
    src = _exposed(src, 1.0, 0.0, 2.0)

    def curve(window: int = 9, contrast_floor: float = 0.03) -> torch.Tensor:
        fit = ScaleFit(1.6, window=window, contrast_floor=contrast_floor)
        return photometric_scale(ref, src, K_b, K_src, T, inv / 1.25, fit)[1]

    default = curve()
    torch.testing.assert_close(default, curve(window=9, contrast_floor=0.03), rtol=0, atol=0)
    for other in (curve(window=15), curve(contrast_floor=0.3), curve(window=0)):
        assert float((other - default).abs().max()) > 1e-3


@pytest.mark.parametrize(("window", "hw"), [(3, (7, 5)), (9, (128, 160)), (15, (40, 33)), (63, (16, 20))])
def test_box_mean_is_the_mean_of_each_window_cut_at_the_edges(window: int, hw: tuple[int, int]) -> None:
    x = 3.0 + torch.randn(2, *hw, generator=torch.Generator().manual_seed(window))
    pooled = F.avg_pool2d(x[:, None], window, 1, window // 2, count_include_pad=False)[:, 0]
    torch.testing.assert_close(box_mean(x, window), pooled, rtol=0, atol=1e-5)
    corner = x[:, : window // 2 + 1, : window // 2 + 1].mean(dim=(1, 2))  # the top-left window, cut to its quarter
    torch.testing.assert_close(box_mean(x, window)[:, 0, 0], corner, rtol=0, atol=1e-5)


def test_local_normalise() -> None:
    ref, src, *_ = _scene()
    gray = src.mean(dim=2, keepdim=True)  # (1, 1, 1, H, W)
    out = local_normalise(gray, 9, 0.03)
    assert out.shape == gray.shape
    same = local_normalise(2.0 * gray + 5.0, 9, 0.03)  # gain and offset: the same up to the floor's share
    assert float((same - out).abs().mean()) < 0.03 and float((same - out).abs().max()) < 0.15
    interior = out[..., 8:-8, 8:-8]
    assert float(interior.mean().abs()) < 0.05 and 0.7 < float(interior.square().mean().sqrt()) < 1.0
    flat = local_normalise(torch.full((2, H, W), 3.0), 9, 0.03)
    assert float(flat.abs().max()) < 1e-5  # a flat image stays 0, its noise (here none) is not amplified
    for seed, value in ((0, 0.1), (1, 0.0), (2, -0.3), (3, 0.0)):
        half = _scene(seed)[0].mean(dim=1)
        half[..., W // 2 :] = value  # a flat half beside texture: the integral image's rounding must not make NaN
        out = local_normalise(half, 9, 0.03)
        assert bool(torch.isfinite(out).all()) and float(out[..., W // 2 + 8 :].abs().max()) < 1e-5
    noise = 0.003 * torch.randn(H, W, generator=torch.Generator().manual_seed(0))
    assert float(local_normalise(noise, 9, 0.03).abs().max()) < 0.5  # the floor bounds faint noise


def _halves(inv: torch.Tensor, left: float, right: float) -> torch.Tensor:
    """Inverse depth whose depth is ``left`` times the truth on the left half and ``right`` times on the right."""
    wrong = torch.full_like(inv, left)
    wrong[..., W // 2 :] = right
    return inv / wrong


def test_the_cells_undo_a_scale_that_differs_across_the_image() -> None:
    ref, src, K_b, K_src, T, inv = _scene()
    fit = ScaleFit(1.6, grid_hw=(4, 4), prior_pixels=5.0)  # about 300 pixels a cell: each its own scale
    factor = photometric_scale_map(ref, src, K_b, K_src, T, _halves(inv, 1.3, 0.8), fit)
    assert factor.shape == (1, 1, H, W)
    # the outer columns of cells (away from the step, where bilinear upsampling blends the two)
    assert float(factor[..., : W // 8].median()) * 1.3 == pytest.approx(1.0, abs=0.05)
    assert float(factor[..., -W // 8 :].median()) * 0.8 == pytest.approx(1.0, abs=0.05)
    # one factor per frame cannot fix both halves: its depth stays far worse
    frame = photometric_scale_map(ref, src, K_b, K_src, T, _halves(inv, 1.3, 0.8), ScaleFit(1.6, grid_hw=(1, 1)))
    assert float(frame.min()) == float(frame.max())

    def l1_rel(factor_b1hw: torch.Tensor) -> float:  # of the corrected depth against the truth
        return float(((_halves(inv, 1.3, 0.8) / factor_b1hw) / inv).reciprocal().sub(1.0).abs().mean())

    assert l1_rel(factor) < 0.5 * l1_rel(frame)


def test_right_depth_gets_factor_1_and_1x1_is_the_frame_fit() -> None:
    ref, src, K_b, K_src, T, inv = _scene(seed=2)
    factor = photometric_scale_map(ref, src, K_b, K_src, T, inv, ScaleFit(1.6, grid_hw=(6, 8)))
    assert float((factor - 1.0).abs().max()) < 0.03
    per_frame = ScaleFit(1.6, grid_hw=(1, 1))
    frame = photometric_scale_map(ref, src, K_b, K_src, T, inv / 1.25, per_frame)
    assert torch.equal(frame[0, 0], photometric_scale(ref, src, K_b, K_src, T, inv / 1.25, per_frame)[0].expand(H, W))


def _rows(inv: torch.Tensor, top: float, bottom: float) -> torch.Tensor:
    """Inverse depth whose depth is ``top`` times the truth in the top half and ``bottom`` times below."""
    wrong = torch.full_like(inv, top)
    wrong[..., H // 2 :, :] = bottom
    return inv / wrong


def test_the_cells_follow_rows_and_each_frame_of_a_batch() -> None:
    fit = ScaleFit(1.6, grid_hw=(4, 4), prior_pixels=5.0)
    scenes = [_scene(seed=5), _scene(seed=6)]
    ref, src, K_b, K_src, T, inv = (torch.cat(parts) for parts in zip(*scenes, strict=True))
    wrong = torch.cat([_rows(inv[:1], 1.3, 0.8), _rows(inv[1:], 0.8, 1.3)])
    factor = photometric_scale_map(ref, src, K_b, K_src, T, wrong, fit)
    assert factor.shape == (2, 1, H, W)
    for b, (top, bottom) in enumerate([(1.3, 0.8), (0.8, 1.3)]):
        assert float(factor[b, :, : H // 8].median()) * top == pytest.approx(1.0, abs=0.05)
        assert float(factor[b, :, -H // 8 :].median()) * bottom == pytest.approx(1.0, abs=0.05)


def test_the_old_scalar_minimum_on_random_curves() -> None:
    """``_curve_minima`` gives the per-frame fit of session 14 (a scalar loop, copied here) on any curve."""
    fit = ScaleFit(1.6)
    S, step = fit.steps, float(fit.log_scales_s[1] - fit.log_scales_s[0])
    rng = np.random.default_rng(0)
    x = np.arange(S)
    curves = np.concatenate(
        [
            rng.uniform(0.5, 1.0, (200, S)),  # noise
            0.6 + 0.01 * (x[None] - rng.uniform(-2, S + 2, (200, 1))) ** 2,  # parabolas, minima in and out of range
            np.full((5, S), 0.7),  # flat
        ]
    )
    log_t, clear_t = _curve_minima(torch.from_numpy(curves), fit)
    for c, log_s, clear in zip(curves, log_t.tolist(), clear_t.tolist(), strict=True):
        k, mid = int(np.argmin(c)), c[S // 2]
        old_fits = 0 < k < S - 1 and mid > 0 and (mid - c[k]) / mid >= fit.min_gain
        assert clear == old_fits
        if old_fits:
            lo, m0, hi = c[k - 1], c[k], c[k + 1]
            denom = lo - 2 * m0 + hi
            offset = 0.5 * (lo - hi) / denom if denom > 0 else 0.0
            assert log_s == pytest.approx(float(fit.log_scales_s[k]) + max(-0.5, min(0.5, offset)) * step, abs=1e-12)


def test_a_cell_with_under_16_pixels_keeps_the_frames_factor() -> None:
    ref, src, K_b, K_src, T, inv = _scene(seed=7)
    # a 64 x 64 grid on 128 x 160 px: 2 x 2.5 px cells, each with at most 5 pixels and about 2 scored
    fit = ScaleFit(1.6, grid_hw=(64, 64), prior_pixels=1.0)
    wrong = _halves(inv, 1.25, 1.25)
    factor = photometric_scale_map(ref, src, K_b, K_src, T, wrong, fit)
    frame = float(photometric_scale(ref, src, K_b, K_src, T, wrong, fit)[0])
    assert torch.allclose(factor, torch.tensor(frame), rtol=1e-5)


def test_cells_without_evidence_keep_the_frames_factor() -> None:
    ref, src, K_b, K_src, T, inv = _scene(seed=3)
    ref[..., W // 2 :] = 0.0  # the right half has no texture: no pixel there is scored
    src[..., W // 2 :] = 0.0
    wrong = _halves(inv, 1.25, 1.25)
    fit = ScaleFit(1.6, grid_hw=(4, 4))
    factor = photometric_scale_map(ref, src, K_b, K_src, T, wrong, fit)
    frame = float(photometric_scale(ref, src, K_b, K_src, T, wrong, fit)[0])
    assert frame * 1.25 == pytest.approx(1.0, abs=0.03)
    assert torch.allclose(factor[..., -W // 8 :], torch.tensor(frame), rtol=1e-5)


def test_a_large_prior_keeps_the_frames_factor_everywhere() -> None:
    ref, src, K_b, K_src, T, inv = _scene(seed=4)
    wrong = _halves(inv, 1.3, 0.8)
    frame = photometric_scale(ref, src, K_b, K_src, T, wrong, ScaleFit(1.6, grid_hw=(4, 4)))[0]
    factor = photometric_scale_map(ref, src, K_b, K_src, T, wrong, ScaleFit(1.6, grid_hw=(4, 4), prior_pixels=1e6))
    # about 300 pixels a cell with gains up to about 0.9 over gain_ref 0.1: weight < 4e-3 on log factors 0.5 apart
    assert torch.allclose(factor, frame.view(1, 1, 1, 1).expand(1, 1, H, W), rtol=2e-3)
    pixels_only = ScaleFit(1.6, grid_hw=(4, 4), prior_pixels=1e6, gain_ref=0.0)  # weight 3e-4
    factor = photometric_scale_map(ref, src, K_b, K_src, T, wrong, pixels_only)
    assert torch.allclose(factor, frame.view(1, 1, 1, 1).expand(1, 1, H, W), rtol=3e-4)
    small = photometric_scale_map(ref, src, K_b, K_src, T, wrong, ScaleFit(1.6, grid_hw=(4, 4), prior_pixels=5.0))
    assert float((small - frame).abs().max()) > 0.1  # and a small prior does move the cells


def _moved(noise: float, gain_ref: float) -> float:
    """How far the right half's cells move from the frame's factor towards their own (0: none, 1: all the way).

    The right half's depth is 0.8 times the truth and the left's 1.3 times (the frame's factor follows the left);
    ``noise`` std of noise on the neighbour's right half makes the error curves there shallower.
    """
    ref, src, K_b, K_src, T, inv = _scene(seed=8)
    src[..., W // 2 :] += noise * torch.randn(src[..., W // 2 :].shape, generator=torch.Generator().manual_seed(0))
    wrong = _halves(inv, 1.3, 0.8)
    fit = ScaleFit(1.6, grid_hw=(4, 4), prior_pixels=200.0, gain_ref=gain_ref)
    frame = float(photometric_scale(ref, src, K_b, K_src, T, wrong, fit)[0])
    right = float(photometric_scale_map(ref, src, K_b, K_src, T, wrong, fit)[..., -W // 8 :].median())
    assert frame * 1.3 == pytest.approx(1.0, abs=0.03)
    return float((np.log(right) - np.log(frame)) / (np.log(1 / 0.8) - np.log(frame)))


def test_the_gain_weights_each_cells_evidence() -> None:
    """With ``gain_ref`` a cell's pixels count by how much better its own factor explains them than the frame's."""
    clean, noisy = _moved(0.0, 0.1), _moved(1.5, 0.1)
    # a deep drop from the frame's factor (the right half's depth is 1.6 times off it: gain ~0.8) counts ~8 times
    assert clean > 0.85
    assert noisy < clean - 0.05  # the shallower curve of a noisy cell moves it less
    # with gain_ref 0 a pixel is a pixel: ~210 scored pixels against a prior of 200 move both alike, half the way
    assert _moved(0.0, 0.0) == pytest.approx(_moved(1.5, 0.0), abs=0.02)
    assert _moved(0.0, 0.0) < 0.65


def test_the_gain_is_measured_from_the_frames_factor(monkeypatch: pytest.MonkeyPatch) -> None:
    """The cells' gain starts at the frame's fitted factor (not at factor 1, where ``min_gain`` is judged)."""
    ref, src, K_b, K_src, T, inv = _scene(seed=8)
    wrong = _halves(inv, 1.3, 0.8)
    fit = ScaleFit(1.6, grid_hw=(4, 4))
    seen: list[float] = []

    def spy(c_gs: torch.Tensor, log_s: torch.Tensor, f: ScaleFit) -> torch.Tensor:
        seen.append(float(log_s))
        return _gain_from(c_gs, log_s, f)

    monkeypatch.setattr(scale_fit, "_gain_from", spy)
    photometric_scale_map(ref, src, K_b, K_src, T, wrong, fit)
    frame = float(photometric_scale(ref, src, K_b, K_src, T, wrong, fit)[0])
    assert len(seen) == 1 and np.exp(seen[0]) == pytest.approx(frame, rel=1e-6)
    assert abs(np.log(frame)) > 0.1  # far from factor 1, so the start matters


def test_the_gain_needs_no_host_sync() -> None:
    """On the meta device any ``.item()`` (a CUDA host sync) raises: the grid index stays a device tensor."""
    fit = ScaleFit(1.6)
    c_gs = torch.rand(48, fit.steps, dtype=torch.float64)
    gain = _gain_from(c_gs.to("meta"), torch.tensor(0.1, dtype=torch.float64, device="meta"), fit)
    assert gain.shape == (48,) and gain.device.type == "meta"


@pytest.mark.parametrize("flat_share", [0.0, 0.3, 0.8, 1.0])
@pytest.mark.parametrize(("hw", "max_pixels"), [((128, 160), 8192), ((128, 160), 2048), ((8, 8), 5), ((5, 3), 100)])
def test_the_fixed_size_pixel_slots_hold_the_same_pixels(
    hw: tuple[int, int], max_pixels: int, flat_share: float
) -> None:
    """Both ways of choosing the scored pixels give the pixels of an explicit stride over the nonzero list."""
    gray = torch.rand(*hw, generator=torch.Generator().manual_seed(hw[0] + max_pixels))
    gray[: int(hw[0] * flat_share)] = 0.5  # ties at a low gradient: fewer pixels above the median
    gx = F.pad(gray[:, 1:] - gray[:, :-1], (0, 1, 0, 0)).abs()
    gy = F.pad(gray[1:, :] - gray[:-1, :], (0, 0, 0, 1)).abs()
    mag = (gx + gy).flatten()
    above = torch.nonzero(mag > mag.median().clamp_min(1e-6)).flatten()
    want = above[:: max(1, -(-above.numel() // max_pixels))]
    idx, real = _textured_pixels(gray, max_pixels, fixed_size=False)
    assert torch.equal(idx, want) and bool(real.all())
    idx, real = _textured_pixels(gray, max_pixels, fixed_size=True)
    assert idx.numel() == min(max_pixels, gray.numel() // 2)
    assert torch.equal(idx[real], want) and bool(real[: want.numel()].all()) and not bool(real[want.numel() :].any())


def test_the_scale_map_needs_no_host_sync() -> None:
    """The factor map runs on the meta device, where ``nonzero`` and ``.item()`` (CUDA host syncs) raise.

    Its fixed-size pixel slots give the CPU's factors to the last bit.
    """
    ref, src, K_b, K_src, T, inv = _scene(seed=3)
    fit = ScaleFit(1.6)
    meta = photometric_scale_map(*(t.to("meta") for t in (ref, src, K_b, K_src, T, inv / 1.2)), fit)
    assert meta.shape == (1, 1, H, W) and meta.device.type == "meta"
    for cells in (False, True):
        on_cpu = _fit(ref, src, K_b, K_src, T, _rows(inv, 1.2, 0.9), fit, cells, fixed_size=False)
        slots = _fit(ref, src, K_b, K_src, T, _rows(inv, 1.2, 0.9), fit, cells, fixed_size=True)
        for a, b in zip(on_cpu, slots, strict=True):
            assert (a is None and b is None) or torch.equal(a, b)


def test_the_gain_from_the_frames_factor_on_random_curves() -> None:
    fit = ScaleFit(1.6)
    S, log_scales = fit.steps, fit.log_scales_s.numpy()
    curves = np.random.default_rng(1).uniform(0.2, 1.0, (50, S))
    curves[0] = 0.0  # an all-zero curve: gain 0
    for log_s in (0.0, float(log_scales[3]), 0.5 * float(log_scales[4] + log_scales[5]), -0.2, 0.3, 9.0, -9.0):
        gain = _gain_from(torch.from_numpy(curves), torch.tensor(log_s, dtype=torch.float64), fit).numpy()
        at = np.array([np.interp(np.clip(log_s, log_scales[0], log_scales[-1]), log_scales, c) for c in curves])
        want = np.where(at > 0, (at - curves.min(axis=1)) / np.where(at > 0, at, 1.0), 0.0)
        np.testing.assert_allclose(gain, want, rtol=1e-12, atol=1e-13)
        assert gain[0] == 0.0 and (gain >= 0).all() and (gain < 1).all()


def test_grid_and_config_checks() -> None:
    fit = ScaleFit(1.6)
    assert fit.steps % 2 == 1 and float(fit.log_scales_s[fit.steps // 2]) == 0.0
    assert float(fit.log_scales_s[-1]) == pytest.approx(np.log(1.6))
    with pytest.raises(ValueError, match="scale_range: must be a finite factor above 1, got 0.9"):
        ScaleFit(0.9)
    assert EstimatorConfig().scale_fit == 1.6  # the default, as the node's parameter
    assert EstimatorConfig(scale_fit=0).validate().scale_fit == 0  # off
    with pytest.raises(ConfigError, match=r"scale_fit: must be 0 \(off\) or a factor in \[1.05, 4\], got 1.01"):
        EstimatorConfig(scale_fit=1.01).validate()
    assert fit.grid_hw == (6, 8) and not fit.per_frame and ScaleFit(1.6, grid_hw=(1, 1)).per_frame
    with pytest.raises(ValueError, match=r"grid_hw: must be two integers in \[1, 64\] \(rows, columns\), got \(0, 8\)"):
        ScaleFit(1.6, grid_hw=(0, 8))
    with pytest.raises(ValueError, match=r"prior_pixels: must be a pixel count in \[1, 1e6\], got 0.5"):
        ScaleFit(1.6, prior_pixels=0.5)
    with pytest.raises(ValueError, match="grid_hw: must be two integers"):
        ScaleFit(1.6, grid_hw=(True, 8))
    assert (EstimatorConfig().scale_fit_rows, EstimatorConfig().scale_fit_cols) == (6, 8)
    with pytest.raises(ConfigError, match=r"scale_fit_cols: must be an integer in \[1, 64\] cells, got 0"):
        EstimatorConfig(scale_fit_cols=0).validate()
    with pytest.raises(ConfigError, match=r"scale_fit_rows: must be an integer in \[1, 64\] cells, got True"):
        EstimatorConfig(scale_fit_rows=True).validate()
    with pytest.raises(ConfigError, match=r"scale_fit_prior_px: must be a pixel count in \[1, 1e6\], got -1.0"):
        EstimatorConfig(scale_fit_prior_px=-1.0).validate()
    assert (fit.window, fit.contrast_floor, fit.min_gain) == (9, 0.03, 0.04)
    assert EstimatorConfig().scale_fit_min_gain == 0.04
    with pytest.raises(ValueError, match=r"min_gain: must be a relative drop in \[0, 1\), got -0.1"):
        ScaleFit(1.6, min_gain=-0.1)
    with pytest.raises(ConfigError, match=r"scale_fit_min_gain: must be a relative drop in \[0, 0.5\], got 0.6"):
        EstimatorConfig(scale_fit_min_gain=0.6).validate()
    assert (EstimatorConfig().scale_fit_window, EstimatorConfig().scale_fit_contrast_floor) == (9, 0.03)
    assert EstimatorConfig(scale_fit_window=0).validate().scale_fit_window == 0  # off
    for bad in (8, 1, 65, -3, True):
        with pytest.raises(ValueError, match=r"window: must be 0 \(off\) or an odd integer in \[3, 63\] px"):
            ScaleFit(1.6, window=bad)
        with pytest.raises(ConfigError, match=rf"scale_fit_window: must be 0 \(off\) or an odd .*, got {bad!r}"):
            EstimatorConfig(scale_fit_window=bad).validate()
    with pytest.raises(ValueError, match=r"contrast_floor: must be in \[1e-4, 10\] \(normalised units\), got 0.0"):
        ScaleFit(1.6, contrast_floor=0.0)
    with pytest.raises(ConfigError, match=r"scale_fit_contrast_floor: must be in \[1e-4, 10\] .*, got 20.0"):
        EstimatorConfig(scale_fit_contrast_floor=20.0).validate()
    assert fit.gain_ref == EstimatorConfig().scale_fit_gain_ref == 0.1
    assert ScaleFit(1.6, gain_ref=0).gain_ref == 0
    assert EstimatorConfig(scale_fit_gain_ref=0).validate().scale_fit_gain_ref == 0
    for bad in (-0.1, 1e-4, 1.5, True):
        with pytest.raises(
            ValueError, match=rf"gain_ref: must be 0 \(off\) or a relative drop in \[0.001, 1\], got {bad}"
        ):
            ScaleFit(1.6, gain_ref=bad)
    with pytest.raises(ConfigError, match=r"scale_fit_gain_ref: must be 0 \(off\) or a relative drop in \[0.001, 1\]"):
        EstimatorConfig(scale_fit_gain_ref=2.0).validate()
    with pytest.raises(ConfigError, match="scale_fit_gain_ref"):
        EstimatorConfig(scale_fit_gain_ref=float("nan")).validate()


def test_the_node_parameters_reach_the_estimator_config() -> None:
    cfg = validate_params(
        {
            "scale_fit_rows": 3,
            "scale_fit_cols": 4,
            "scale_fit_prior_px": 80,
            "scale_fit_gain_ref": 0.2,
            "scale_fit_window": 15,
            "scale_fit_contrast_floor": 0.1,
            "scale_fit_min_gain": 0.02,
        }
    ).estimator_config()
    assert (cfg.scale_fit_rows, cfg.scale_fit_cols, cfg.scale_fit_prior_px, cfg.scale_fit_gain_ref) == (3, 4, 80.0, 0.2)
    assert (cfg.scale_fit_window, cfg.scale_fit_contrast_floor, cfg.scale_fit_min_gain) == (15, 0.1, 0.02)
    shipped = load_params_file(Path(__file__).parents[2] / "config" / "maskmvs.yaml").estimator_config()
    assert (shipped.scale_fit_rows, shipped.scale_fit_cols, shipped.scale_fit_prior_px) == (6, 8, 50.0)
    assert shipped.scale_fit_gain_ref == 0.1
    assert (shipped.scale_fit_window, shipped.scale_fit_contrast_floor, shipped.scale_fit_min_gain) == (9, 0.03, 0.04)
    with pytest.raises(ConfigError, match="scale_fit_window"):
        validate_params({"scale_fit_window": 8})  # validate_params builds the estimator config
    with pytest.raises(ConfigError, match="scale_fit_rows"):
        validate_params({"scale_fit_rows": 0})
