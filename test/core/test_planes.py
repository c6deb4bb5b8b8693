"""Depth-plane samplers (paper Sec. 4.1), the depth histogram, and plane-set YAML files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from maskmvs_ros.core.planes import (
    PAPER_HIST16_M,
    AdaptivePlanes,
    DepthHistogram,
    check_planes,
    histogram_planes,
    inverse_depth_planes,
    is_log_spaced,
    load_planes,
    log_depth_planes,
    save_planes,
)
from maskmvs_ros.errors import ConfigError

# Fig. 4(a) of the paper (pgfplots coordinates of the vertical lines), metres.
PAPER_FIG4A_M = (
    1.1162109375, 1.353515625, 1.595703125, 1.8359375, 2.078125, 2.375, 2.7265625, 3.15234375,
    3.701171875, 4.5234375, 5.42578125, 6.2890625, 8.0234375, 11.765625, 17.859375, 25.7031269073486,
)  # fmt: skip


class TestInverseDepthPlanes:
    def test_paper_formula(self) -> None:
        """1/d_i = (1/d_min - 1/d_max) i / (D - 1) + 1/d_max, i = 0..D-1 (paper ablation, D=16, 0.5-50 m)."""
        d = inverse_depth_planes(0.5, 50.0, 16)
        i = np.arange(16)
        expected = 1.0 / ((1 / 0.5 - 1 / 50.0) * i / 15 + 1 / 50.0)
        np.testing.assert_allclose(d, np.sort(expected), rtol=1e-12)

    def test_endpoints_and_order(self) -> None:
        d = inverse_depth_planes(0.5, 50.0, 16)
        assert d[0] == pytest.approx(0.5, rel=1e-12) and d[-1] == pytest.approx(50.0, rel=1e-12)
        assert np.all(np.diff(d) > 0), "nearest plane first"
        np.testing.assert_allclose(np.diff(1.0 / d), -(2.0 - 0.02) / 15, rtol=1e-9)

    def test_two_planes_are_the_endpoints(self) -> None:
        np.testing.assert_allclose(inverse_depth_planes(1.0, 4.0, 2), [1.0, 4.0])

    @pytest.mark.parametrize(
        ("args", "match"),
        [
            ((0.5, 10.0, 1), "num_planes: need at least 2, got 1"),
            ((0.0, 10.0, 16), "d_min=0.0"),
            ((-1.0, 10.0, 16), "d_min=-1.0"),
            ((5.0, 5.0, 16), "d_max=5.0"),
            ((5.0, 2.0, 16), "d_max=2.0"),
            ((0.5, float("inf"), 16), "d_max=inf"),
            ((float("nan"), 10.0, 16), "d_min=nan"),
        ],
    )
    def test_bad_parameters(self, args, match) -> None:
        with pytest.raises(ConfigError, match=match):
            inverse_depth_planes(*args)


class TestLogDepthPlanes:
    def test_a_geometric_series_with_exact_ends(self) -> None:
        """Every plane is the same factor deeper than the one before; 0.5-10 m in 16 planes: 20^(1/15)."""
        d = log_depth_planes(0.5, 10.0, 16)
        assert d[0] == 0.5 and d[-1] == 10.0 and d.shape == (16,)
        np.testing.assert_allclose(d[1:] / d[:-1], 20.0 ** (1 / 15), rtol=1e-12)

    def test_its_widest_relative_gap_is_narrower_than_inverse_depths(self) -> None:
        """Uniform inverse depth leaves 4.41-10 m as one gap (2.27x); log depth steps 1.22x everywhere."""
        inv, log = inverse_depth_planes(0.5, 10.0, 16), log_depth_planes(0.5, 10.0, 16)
        assert (inv[1:] / inv[:-1]).max() == pytest.approx(10.0 / 4.411765, rel=1e-6)
        assert (log[1:] / log[:-1]).max() == pytest.approx(1.2211, rel=1e-4)

    def test_is_log_spaced_tells_the_sets_apart(self) -> None:
        assert is_log_spaced(log_depth_planes(0.5, 10.0, 16)) and is_log_spaced([0.8, 1.6, 3.2, 6.4])
        assert not is_log_spaced(inverse_depth_planes(0.5, 10.0, 16)) and not is_log_spaced(PAPER_HIST16_M)
        assert not is_log_spaced([1.0, 2.0, 4.0, 8.1])

    @pytest.mark.parametrize(
        ("args", "match"),
        [
            ((0.5, 10.0, 1), "num_planes: need at least 2, got 1"),
            ((0.0, 10.0, 16), "d_min=0.0"),
            ((5.0, 2.0, 16), "d_max=2.0"),
            ((0.5, float("inf"), 16), "d_max=inf"),
        ],
    )
    def test_bad_parameters(self, args, match) -> None:
        with pytest.raises(ConfigError, match=match):
            log_depth_planes(*args)


def _uniform_hist(lo: float, hi: float, d_max: float = 10.0, bins: int = 200) -> DepthHistogram:
    h = DepthHistogram(d_max=d_max, bins=bins)
    h.add(np.linspace(lo, hi, 200_001)[1:-1])
    return h


class TestDepthHistogram:
    def test_counts_ignore_invalid_depths(self) -> None:
        h = DepthHistogram(d_max=10.0, bins=10)
        h.add(np.array([[0.5, np.nan, -1.0], [0.0, np.inf, 9.5], [10.5, 3.2, 3.3]], dtype=np.float32))
        assert h.total == 4
        np.testing.assert_array_equal(h.counts, [1, 0, 0, 2, 0, 0, 0, 0, 0, 1])
        np.testing.assert_allclose(h.cdf(), [0, 0.25, 0.25, 0.25, 0.75, 0.75, 0.75, 0.75, 0.75, 0.75, 1.0])

    def test_empty_histogram_raises(self) -> None:
        with pytest.raises(ConfigError, match="empty"):
            DepthHistogram().quantile(np.array([0.5]))

    @pytest.mark.parametrize(
        ("kwargs", "match"), [({"bins": 1}, "bins: need at least 2, got 1"), ({"d_max": 0.0}, "d_max")]
    )
    def test_bad_construction(self, kwargs, match) -> None:
        with pytest.raises(ConfigError, match=match):
            DepthHistogram(**kwargs)

    def test_quantiles_of_uniform(self) -> None:
        h = _uniform_hist(1.0, 5.0)
        theta = np.linspace(0.0, 1.0, 41)
        np.testing.assert_allclose(h.quantile(theta), 1.0 + 4.0 * theta, atol=0.05)

    def test_quantiles_across_an_empty_gap(self) -> None:
        """Half the mass on [1, 2] m, half on [4, 5] m: no quantile falls inside the empty gap."""
        h = DepthHistogram(d_max=10.0, bins=200)
        h.add(np.concatenate([np.linspace(1.0, 2.0, 50_002)[1:-1], np.linspace(4.0, 5.0, 50_002)[1:-1]]))
        theta = np.array([0.0, 0.001, 0.25, 0.499, 0.501, 0.75, 0.999, 1.0])
        expected = np.array([1.0, 1.002, 1.5, 1.998, 4.002, 4.5, 4.998, 5.0])
        np.testing.assert_allclose(h.quantile(theta), expected, atol=0.05)


class TestHistogramPlanes:
    def test_theta_formula(self) -> None:
        """theta_i = theta_min + (theta_max - theta_min) i / D, d_i = P^-1(theta_i), i = 0..D-1."""
        h = _uniform_hist(1.0, 5.0)
        D, t0, t1 = 16, 0.1, 1.0
        theta = t0 + (t1 - t0) * np.arange(D) / D
        d = histogram_planes(h, D, t0, t1)
        np.testing.assert_allclose(d, h.quantile(theta), rtol=1e-12)
        assert d[0] == pytest.approx(1.4, abs=0.05)  # P^-1(0.1); theta_max = 1 itself is never sampled
        assert d[-1] == pytest.approx(1.0 + 4.0 * (0.1 + 0.9 * 15 / 16), abs=0.05)

    def test_uniform_distribution_matches_analytic_quantiles(self) -> None:
        h = _uniform_hist(1.0, 5.0)
        theta = 0.1 + 0.9 * np.arange(16) / 16
        d = histogram_planes(h, 16, 0.1, 1.0)
        bin_width = 10.0 / 200
        assert np.max(np.abs(d - (1.0 + 4.0 * theta))) < bin_width

    def test_exponential_distribution_matches_analytic_quantiles(self) -> None:
        scale = 2.0
        rng = np.random.default_rng(0)
        samples = rng.exponential(scale, 400_000)
        h = DepthHistogram(d_max=float(samples.max()) * 1.001, bins=200)
        h.add(samples)
        theta = 0.1 + 0.9 * np.arange(16) / 16
        d = histogram_planes(h, 16, 0.1, 1.0)
        bin_width = h.edges[1] - h.edges[0]
        np.testing.assert_array_less(np.abs(d - (-scale * np.log1p(-theta))), bin_width)
        assert np.all(np.diff(d) > 0)

    def test_theta_min_zero_gives_a_positive_first_plane(self) -> None:
        """theta_min = 0 is allowed: the first plane is the nearest depth seen, not 0 m."""
        d = histogram_planes(_uniform_hist(1.0, 5.0), 8, 0.0, 1.0)
        assert d[0] == pytest.approx(1.0, abs=0.05)
        check_planes(d)

    def test_point_mass_still_gives_increasing_planes(self) -> None:
        h = DepthHistogram(d_max=10.0, bins=200)
        h.add(np.full(1000, 3.01))
        d = histogram_planes(h, 4, 0.1, 1.0)
        assert np.all(np.diff(d) > 0) and np.all(np.abs(d - 3.0) < 0.05)

    @pytest.mark.parametrize(
        ("args", "match"),
        [
            ((1, 0.1, 1.0), "num_planes: need at least 2, got 1"),
            ((16, 0.5, 0.5), "0.5, 0.5"),
            ((16, -0.1, 1.0), "-0.1, 1.0"),
            ((16, 0.1, 1.5), "0.1, 1.5"),
        ],
    )
    def test_bad_parameters(self, args, match) -> None:
        with pytest.raises(ConfigError, match=match):
            histogram_planes(_uniform_hist(1.0, 5.0), *args)


class TestPlaneFiles:
    def test_paper_hist16_yaml_is_the_papers_planes(self, repo_root: Path) -> None:
        d = load_planes(repo_root / "config" / "planes" / "paper_hist16.yaml")
        assert d.shape == (16,)
        np.testing.assert_allclose(d, PAPER_FIG4A_M, atol=1e-3)
        np.testing.assert_array_equal(d, PAPER_HIST16_M)

    def test_save_load_round_trip(self, tmp_path: Path) -> None:
        p = tmp_path / "planes.yaml"
        planes = inverse_depth_planes(0.5, 10.0, 8)
        save_planes(p, planes, method="inverse", source="test")
        np.testing.assert_allclose(load_planes(p), planes, atol=1e-6)
        assert "method: inverse" in p.read_text()
        assert list(tmp_path.iterdir()) == [p], "no partial files left behind"

    def test_save_refuses_to_overwrite(self, tmp_path: Path) -> None:
        p = tmp_path / "planes.yaml"
        save_planes(p, [1.0, 2.0])
        with pytest.raises(ConfigError, match="exists"):
            save_planes(p, [1.0, 3.0])
        save_planes(p, [1.0, 3.0], overwrite=True)
        np.testing.assert_allclose(load_planes(p), [1.0, 3.0])

    @pytest.mark.parametrize(
        ("text", "match"),
        [
            ("planes: [1.0, 2.0, 2.0]", "strictly increasing"),
            ("planes: [1.0, -2.0]", "> 0 m"),
            ("planes: [1.0, .nan]", "finite"),
            ("planes: [1.0]", "at least 2"),
            ("depths: [1.0, 2.0]", "key 'planes'"),
            ("planes: [1.0, 2.0", "not valid YAML"),
        ],
    )
    def test_bad_files(self, tmp_path: Path, text: str, match: str) -> None:
        p = tmp_path / "bad.yaml"
        p.write_text(text)
        with pytest.raises(ConfigError, match=match) as info:
            load_planes(p)
        assert "bad.yaml" in str(info.value)

    def test_missing_file(self, tmp_path: Path) -> None:
        with pytest.raises(ConfigError, match="cannot read"):
            load_planes(tmp_path / "nope.yaml")


class TestAdaptivePlanes:
    def test_scales_the_initial_set_to_the_median_depth(self) -> None:
        initial = inverse_depth_planes(0.5, 10.0, 16)
        adaptive = AdaptivePlanes(initial)
        depth = np.full((20, 30), 0.6)
        depth[:5] = np.nan  # invalid pixels are ignored
        planes = adaptive.update(depth)
        np.testing.assert_allclose(planes, initial * 0.6 / np.sqrt(5.0))
        np.testing.assert_array_equal(adaptive.current_m, planes)
        adaptive.reset()
        np.testing.assert_array_equal(adaptive.current_m, initial)

    def test_too_few_valid_depths_keep_the_planes(self) -> None:
        adaptive = AdaptivePlanes(inverse_depth_planes(0.5, 10.0, 8))
        depth = np.full((10, 10), np.nan)
        depth[0, :3] = 50.0  # 3 % valid
        np.testing.assert_array_equal(adaptive.update(depth), adaptive.initial_m)

    def test_scale_is_clamped(self) -> None:
        adaptive = AdaptivePlanes(inverse_depth_planes(0.5, 10.0, 8), scale_range=(0.1, 10.0))
        np.testing.assert_allclose(adaptive.update(np.full((4, 4), 1e6)), adaptive.initial_m * 10.0)
