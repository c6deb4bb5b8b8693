"""Depth error metrics against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maskmvs_ros.core.metrics import METRIC_KEYS, DepthMetrics, average_metrics, compute_metrics, valid_gt_mask
from maskmvs_ros.errors import EstimatorError

NAN = float("nan")


class TestComputeMetrics:
    def test_hand_computed_values(self) -> None:
        """Two valid pixels: (pred 2, gt 1) and (pred 2, gt 4); the other two GT pixels are invalid."""
        pred = np.array([[2.0, 2.0], [7.0, 3.0]])
        gt = np.array([[1.0, 4.0], [NAN, 0.0]])
        m = compute_metrics(pred, gt)
        assert m is not None and m.num_pixels == 2
        # |2-1|/1 = 1, |2-4|/4 = 0.5
        assert m.l1_rel == pytest.approx(0.75)
        assert m.abs_rel == pytest.approx(0.75)
        # |1/2 - 1| = 0.5, |1/2 - 1/4| = 0.25
        assert m.l1_inv == pytest.approx(0.375)
        # z = (log 2, -log 2): mean z^2 = log(2)^2, mean z = 0
        assert m.sc_inv == pytest.approx(math.log(2.0))
        # sqrt((1 + 4) / 2)
        assert m.rmse == pytest.approx(math.sqrt(2.5))
        # ratios 2 and 2: neither under 1.25
        assert m.delta_1_25 == 0.0
        assert m.coverage == 1.0
        # d/g = 2 and 0.5: the median of two is their mean
        assert m.scale_ratio == pytest.approx(1.25)

    def test_sc_inv_ignores_global_scale(self) -> None:
        gt = np.array([1.0, 2.0, 3.0, 5.0])
        m = compute_metrics(1.7 * gt, gt)
        assert m.sc_inv == pytest.approx(0.0, abs=1e-7)
        assert m.scale_ratio == pytest.approx(1.7)
        assert m.l1_rel == pytest.approx(0.7)
        assert m.l1_inv == pytest.approx(np.mean(np.abs(1 / (1.7 * gt) - 1 / gt)))

    def test_sc_inv_three_pixels(self) -> None:
        """Z = (log 2, 0, 0): sqrt(mean z^2 - mean(z)^2) = log 2 * sqrt(1/3 - 1/9)."""
        m = compute_metrics(np.array([2.0, 1.0, 3.0]), np.array([1.0, 1.0, 3.0]))
        assert m.sc_inv == pytest.approx(math.log(2.0) * math.sqrt(2.0 / 9.0))
        assert m.delta_1_25 == pytest.approx(2.0 / 3.0)
        assert m.rmse == pytest.approx(math.sqrt(1.0 / 3.0))

    def test_perfect_prediction(self) -> None:
        gt = np.linspace(0.6, 9.0, 20).reshape(4, 5).astype(np.float32)
        m = compute_metrics(gt.copy(), gt)
        for key in ("l1_rel", "l1_inv", "sc_inv", "abs_rel", "rmse"):
            assert getattr(m, key) == pytest.approx(0.0, abs=1e-6), key
        assert m.delta_1_25 == 1.0 and m.coverage == 1.0 and m.num_pixels == 20

    def test_depth_range_is_honoured(self) -> None:
        """GT outside [min_depth, max_depth] m is excluded; the bounds themselves count."""
        gt = np.array([0.4, 0.5, 2.0, 10.0, 10.5])
        pred = np.array([100.0, 1.0, 2.0, 10.0, 100.0])
        m = compute_metrics(pred, gt, min_depth=0.5, max_depth=10.0)
        assert m.num_pixels == 3
        assert m.l1_rel == pytest.approx((1.0 + 0.0 + 0.0) / 3)
        m2 = compute_metrics(pred, gt, min_depth=1.0, max_depth=5.0)
        assert m2.num_pixels == 1 and m2.l1_rel == 0.0

    def test_coverage_counts_non_finite_predictions(self) -> None:
        gt = np.array([1.0, 2.0, 3.0, 4.0])
        pred = np.array([1.0, NAN, -1.0, 4.4])
        m = compute_metrics(pred, gt)
        assert m.num_pixels == 2
        assert m.coverage == pytest.approx(0.5)
        assert m.l1_rel == pytest.approx(0.05)

    def test_nothing_valid_gives_none(self) -> None:
        assert compute_metrics(np.ones((2, 2)), np.full((2, 2), NAN)) is None
        assert compute_metrics(np.full((2, 2), NAN), np.ones((2, 2))) is None

    def test_shape_mismatch(self) -> None:
        with pytest.raises(EstimatorError, match=r"\(2, 3\).*\(3, 2\)"):
            compute_metrics(np.ones((2, 3)), np.ones((3, 2)))

    def test_bad_range(self) -> None:
        with pytest.raises(EstimatorError, match="min_depth"):
            compute_metrics(np.ones(3), np.ones(3), min_depth=5.0, max_depth=1.0)

    def test_valid_gt_mask(self) -> None:
        np.testing.assert_array_equal(
            valid_gt_mask(np.array([NAN, np.inf, 0.3, 0.5, 50.0, 51.0])), [False, False, False, True, True, False]
        )


class TestAverageMetrics:
    def test_per_frame_mean_not_per_pixel(self) -> None:
        """Frame 1 has 1 pixel with l1_rel 1.0, frame 2 has 3 perfect pixels: the mean is 0.5, not 0.25."""
        a = compute_metrics(np.array([2.0]), np.array([1.0]))
        b = compute_metrics(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0]))
        avg = average_metrics([a, None, b])
        assert set(avg) == set(METRIC_KEYS)
        assert avg["l1_rel"] == pytest.approx(0.5)
        assert avg["l1_inv"] == pytest.approx(0.25)
        assert avg["delta_1_25"] == pytest.approx(0.5)

    def test_accepts_dicts(self) -> None:
        rows = [
            DepthMetrics(1.0, 2.0, 3.0, 1.0, 4.0, 0.5, 1.0, 1.2, 10).as_dict(),
            {k: 0.0 for k in METRIC_KEYS},
        ]
        avg = average_metrics(rows)
        assert avg == {
            "l1_rel": 0.5,
            "l1_inv": 1.0,
            "sc_inv": 1.5,
            "abs_rel": 0.5,
            "rmse": 2.0,
            "delta_1_25": 0.25,
            "coverage": 0.5,
            "scale_ratio": 0.6,
        }

    def test_empty_gives_nan(self) -> None:
        avg = average_metrics([None])
        assert all(math.isnan(v) for v in avg.values())
