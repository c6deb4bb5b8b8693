"""Training targets and losses (paper Sec. 3.2, 3.3)."""

from __future__ import annotations

import math

import pytest
import torch

from maskmvs_ros.training.losses import (
    BALANCE_MIN_SHARE,
    DISP_SCALE_WEIGHTS,
    MASK_SCALE_WEIGHTS,
    downsample_nearest,
    gt_masks,
    inv_depth_l1,
    log_gradient_l1,
    mask_bce,
)

NAN = float("nan")
PLANES = torch.tensor([1.0, 2.0, 4.0])


def _depth() -> torch.Tensor:
    """(1, 1, 2, 3) depth in m, one invalid pixel; 2.0 lies exactly on a plane."""
    return torch.tensor([[[[0.5, 2.0, 3.0], [5.0, NAN, 1.5]]]])


def _scales(x_b1hw: torch.Tensor, n: int) -> list[tuple[int, int]]:
    h, w = x_b1hw.shape[-2:]
    return [(-(-h // 2**s), -(-w // 2**s)) for s in range(n)]


class TestGtMasks:
    def test_matches_depth_le_plane(self) -> None:
        depth = _depth()
        m = gt_masks(depth, PLANES)
        assert m.shape == (1, 3, 2, 3) and m.dtype == depth.dtype
        for i, d_i in enumerate(PLANES):
            expected = (torch.nan_to_num(depth[:, 0], nan=float("inf")) <= d_i).float()
            torch.testing.assert_close(m[:, i], expected)

    def test_hand_values(self) -> None:
        m = gt_masks(_depth(), PLANES)[0]
        # pixel (0, 1) has depth 2.0: behind plane 1 m, on plane 2 m (counts as in front), in front of 4 m.
        assert m[:, 0, 1].tolist() == [0.0, 1.0, 1.0]
        assert m[:, 1, 0].tolist() == [0.0, 0.0, 0.0]  # 5 m: behind every plane
        assert m[:, 1, 1].tolist() == [0.0, 0.0, 0.0]  # invalid
        assert torch.all(m[1:] >= m[:-1]), "masks never decrease with plane depth"


class TestMaskBce:
    def test_perfect_masks_give_about_zero(self) -> None:
        depth = torch.rand(2, 1, 16, 24) * 5 + 0.5
        valid = torch.ones_like(depth, dtype=torch.bool)
        masks = [gt_masks(downsample_nearest(depth, s), PLANES) for s in _scales(depth, 4)]
        loss = mask_bce(masks, depth, valid, PLANES)
        assert 0.0 <= loss.item() < 1e-5

    def test_uniform_half_masks_give_log2_per_scale(self) -> None:
        depth = torch.rand(1, 1, 16, 24) * 5 + 0.5
        valid = torch.ones_like(depth, dtype=torch.bool)
        masks = [torch.full((1, 3, h, w), 0.5) for h, w in _scales(depth, 4)]
        loss = mask_bce(masks, depth, valid, PLANES)
        assert loss.item() == pytest.approx(math.log(2.0) * sum(MASK_SCALE_WEIGHTS), rel=1e-5)

    def test_invalid_pixels_do_not_count(self) -> None:
        depth = _depth()
        valid = torch.isfinite(depth)
        perfect = gt_masks(depth, PLANES)
        wrong_where_invalid = perfect.clone()
        wrong_where_invalid[..., 1, 1] = 1.0 - wrong_where_invalid[..., 1, 1]
        a = mask_bce([perfect], depth, valid, PLANES)
        b = mask_bce([wrong_where_invalid], depth, valid, PLANES)
        assert a.item() < 1e-5 and b.item() == pytest.approx(a.item(), abs=1e-6)
        wrong_where_valid = perfect.clone()
        wrong_where_valid[..., 0, 0] = 1.0 - wrong_where_valid[..., 0, 0]
        assert mask_bce([wrong_where_valid], depth, valid, PLANES).item() > 1.0

    def test_balanced_counts_each_planes_two_classes_half_each(self) -> None:
        """Hand values: 1 positive among 4 pixels costs as much as the 3 negatives together."""
        depth = torch.tensor([[[[1.5, 3.0], [3.0, 3.0]]]])  # plane 2 m: one pixel in front, three behind
        valid = torch.ones_like(depth, dtype=torch.bool)
        planes = torch.tensor([2.0])
        target = gt_masks(depth, planes)
        masks = torch.where(target > 0.5, torch.full_like(target, 0.6), torch.full_like(target, 0.3))
        bce_pos, bce_neg = -math.log(0.6), -math.log(0.7)
        plain = mask_bce([masks], depth, valid, planes).item()
        assert plain == pytest.approx((bce_pos + 3 * bce_neg) / 4, rel=1e-5)
        balanced = mask_bce([masks], depth, valid, planes, balanced=True).item()
        # share 1/4: positives weigh 0.5 / 0.25 = 2, negatives 0.5 / 0.75 = 2/3; the mean weight is 1
        assert balanced == pytest.approx((2 * bce_pos + 3 * (2 / 3) * bce_neg) / 4, rel=1e-5)
        assert balanced == pytest.approx(0.5 * bce_pos + 0.5 * bce_neg, rel=1e-5)

    def test_balanced_clamps_a_rare_class(self) -> None:
        """One positive among 100 pixels weighs 0.5 / 0.1 = 5, not 50; perfect masks still cost about 0."""
        depth = torch.full((1, 1, 10, 10), 3.0)
        depth[0, 0, 0, 0] = 1.0
        valid = torch.ones_like(depth, dtype=torch.bool)
        planes = torch.tensor([2.0])
        target = gt_masks(depth, planes)
        assert mask_bce([target], depth, valid, planes, balanced=True).item() < 1e-5
        masks = torch.where(target > 0.5, torch.full_like(target, 0.5), torch.full_like(target, 1e-6))
        got = mask_bce([masks], depth, valid, planes, balanced=True).item()
        assert got == pytest.approx(0.5 / BALANCE_MIN_SHARE * math.log(2.0) / 100, rel=1e-3)


class TestInvDepthL1:
    def test_perfect_prediction_is_zero(self) -> None:
        depth = torch.rand(2, 1, 20, 30) * 5 + 0.5
        depth[0, 0, 3, 4] = NAN
        valid = torch.isfinite(depth)
        inv = torch.where(valid, 1.0 / torch.nan_to_num(depth, nan=1.0), torch.zeros_like(depth))
        preds = [downsample_nearest(inv, s) for s in _scales(depth, 6)]
        assert inv_depth_l1(preds, depth, valid).item() == 0.0

    def test_constant_offset_weighted_over_scales(self) -> None:
        """An error of c (1/m) at every valid pixel of every scale costs c * (0.5 + 5 * 0.1)."""
        depth = torch.full((1, 1, 16, 16), 2.0)
        valid = torch.ones_like(depth, dtype=torch.bool)
        c = 0.25
        preds = [torch.full((1, 1, h, w), 0.5 + c) for h, w in _scales(depth, 6)]
        assert inv_depth_l1(preds, depth, valid).item() == pytest.approx(c * sum(DISP_SCALE_WEIGHTS))
        assert DISP_SCALE_WEIGHTS == (0.5, 0.1, 0.1, 0.1, 0.1, 0.1)

    def test_invalid_pixels_are_ignored(self) -> None:
        depth = _depth()
        valid = torch.isfinite(depth)
        pred = torch.where(valid, 1.0 / torch.nan_to_num(depth, nan=1.0), torch.full_like(depth, 99.0))
        assert inv_depth_l1([pred], depth, valid).item() == pytest.approx(0.0, abs=1e-7)

    def test_relative_weights_each_error_by_its_depth(self) -> None:
        """``relative``: the error at a pixel of depth z counts z times (hand values, one scale)."""
        depth = _depth()  # valid depths 0.5, 2, 3, 5, 1.5 m
        valid = torch.isfinite(depth)
        inv = torch.where(valid, 1.0 / torch.nan_to_num(depth, nan=1.0), torch.zeros_like(depth))
        pred = inv + 0.1
        z = depth[valid]
        assert inv_depth_l1([pred], depth, valid, relative=True).item() == pytest.approx(
            DISP_SCALE_WEIGHTS[0] * (0.1 * z).mean().item()
        )
        assert inv_depth_l1([pred], depth, valid).item() == pytest.approx(DISP_SCALE_WEIGHTS[0] * 0.1)

    def test_relative_is_the_l1_rel_of_a_small_depth_error(self) -> None:
        """A 1% depth error everywhere costs about 0.01 per unit of scale weight, near or far."""
        depth = torch.tensor([[[[0.5, 1.0], [4.0, 9.0]]]])
        valid = torch.ones_like(depth, dtype=torch.bool)
        pred = 1.0 / (depth * 1.01)
        loss = inv_depth_l1([pred], depth, valid, relative=True).item() / DISP_SCALE_WEIGHTS[0]
        assert loss == pytest.approx(0.01, rel=0.02)


class TestLogGradientL1:
    def test_a_depth_map_off_by_one_factor_scores_zero(self) -> None:
        depth = torch.rand(2, 1, 24, 32) * 5 + 0.5
        valid = torch.ones_like(depth, dtype=torch.bool)
        assert log_gradient_l1(1.0 / (1.7 * depth), depth, valid).item() == pytest.approx(0.0, abs=1e-6)
        assert log_gradient_l1(1.0 / depth.flip(-1), depth, valid).item() > 0.1

    def test_hand_value_of_a_ramp_against_a_flat_wall(self) -> None:
        """GT a flat wall at 2 m, prediction a horizontal ramp of log step a: only x pairs cost, a * s at
        stride s; strides 1, 2, 4, 8 over a 16-wide image, averaged over the four strides.
        """
        a = 0.01
        depth = torch.full((1, 1, 4, 16), 2.0)
        valid = torch.ones_like(depth, dtype=torch.bool)
        pred = 0.5 * torch.exp(-a * torch.arange(16.0)).view(1, 1, 1, 16).expand(1, 1, 4, 16)
        # stride 8 leaves 2 columns and 1 row: one x pair, no y pair.
        expected = sum(a * s for s in (1, 2, 4, 8)) / 4
        assert log_gradient_l1(pred, depth, valid).item() == pytest.approx(expected, rel=1e-4)

    def test_invalid_pixels_break_their_pairs(self) -> None:
        depth = torch.full((1, 1, 1, 4), 2.0)
        depth[..., 2] = NAN
        valid = torch.isfinite(depth)
        pred = torch.tensor([[[[0.5, 0.5, 99.0, 0.5]]]])  # only the invalid pixel is wrong
        assert log_gradient_l1(pred, depth, valid, scales=1).item() == pytest.approx(0.0, abs=1e-7)

    def test_no_valid_pixel_gives_zero_and_nan_gt_keeps_the_gradient_finite(self) -> None:
        depth = torch.full((1, 1, 8, 8), NAN)
        pred = torch.rand(1, 1, 8, 8, requires_grad=True)
        assert log_gradient_l1(pred, depth, torch.isfinite(depth)).item() == 0.0
        depth[..., :4] = 2.0
        loss = log_gradient_l1(pred.bfloat16(), depth, torch.isfinite(depth))
        loss.backward()
        assert loss.dtype == torch.float32 and torch.isfinite(pred.grad).all() and loss.item() > 0
        with pytest.raises(ValueError, match="scales"):
            log_gradient_l1(pred, depth, torch.isfinite(depth), scales=0)

    def test_a_coarse_prediction_is_scored_against_the_resized_gt(self) -> None:
        depth = torch.rand(1, 1, 32, 48) * 3 + 1
        valid = torch.ones_like(depth, dtype=torch.bool)
        coarse = 1.0 / downsample_nearest(depth, (16, 24))
        assert log_gradient_l1(coarse, depth, valid).item() == pytest.approx(0.0, abs=1e-6)
