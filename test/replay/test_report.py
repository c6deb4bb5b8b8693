"""Replay metrics against a hand computation from the output bag and the GT, the oracle median,
depth bins, the JSON document and the printed table.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from replay_helpers import depth_by_stamp, read_mcap, read_rosbags

from maskmvs_ros.core.metrics import METRIC_KEYS
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.replay.harness import ReplayHarness, ReplayOptions
from maskmvs_ros.replay.report import MetricsCollector, build_report, evaluate_frame, format_table, write_json


def _hand_metrics(d: np.ndarray, g: np.ndarray, published: np.ndarray, lo: float, hi: float) -> dict[str, float]:
    """The paper's metrics written out with numpy, over GT in [lo, hi) (hi inclusive at 50 m)."""
    valid = np.isfinite(g) & (g >= lo) & ((g < hi) if hi < 50 else (g <= hi))
    both = valid & np.isfinite(d) & (d > 0)
    dd, gg = d[both].astype(np.float64), g[both].astype(np.float64)
    z = np.log(dd) - np.log(gg)
    return {
        "l1_rel": np.mean(np.abs(dd - gg) / gg),
        "l1_inv": np.mean(np.abs(1 / dd - 1 / gg)),
        "sc_inv": np.sqrt(np.mean(z**2) - np.mean(z) ** 2),
        "abs_rel": np.mean(np.abs(dd - gg) / gg),
        "rmse": np.sqrt(np.mean((dd - gg) ** 2)),
        "delta_1_25": np.mean(np.maximum(dd / gg, gg / dd) < 1.25),
        "coverage": np.sum(valid & np.isfinite(published)) / np.sum(valid),
        "scale_ratio": np.median(dd / gg),
    }


@pytest.fixture(scope="module")
def evaluated(seq_bag, tmp_path_factory):
    """Replay with min_confidence 0 (published = dense) and 0.4 (published filtered), with reports."""
    from replay_helpers import FAST

    from maskmvs_ros.stream.params import validate_params

    runs = {}
    for conf in (0.0, 0.4):
        out = tmp_path_factory.mktemp("report") / "out"
        collector = MetricsCollector()
        harness = ReplayHarness(
            validate_params({**FAST, "min_confidence": conf}), ReplayOptions(gt_depth_topic="/camera/depth_gt")
        )
        result = harness.run(seq_bag, out, [collector])
        runs[conf] = (out, result, collector, build_report(result, collector))
    return runs


def test_metrics_match_a_hand_computation(evaluated, seq_bag) -> None:
    out0, _, _, report0 = evaluated[0.0]
    out4, _, _, report4 = evaluated[0.4]
    dense = depth_by_stamp(read_rosbags(out0))  # min_confidence 0: the published depth is the dense depth
    filtered = depth_by_stamp(read_mcap(out4))
    gt = depth_by_stamp(read_rosbags(seq_bag), "/camera/depth_gt")
    assert sorted(dense) == sorted(filtered) and len(dense) == report0["frames_evaluated"] >= 5
    assert any(np.isnan(filtered[s]).any() for s in filtered), "min_confidence 0.4 should drop some pixels"
    rows0, rows4, oracle = [], [], []
    for stamp in sorted(dense):
        g = gt[stamp][::2, ::2]  # nearest neighbour from 80x64 to 40x32
        rows0.append(_hand_metrics(dense[stamp], g, dense[stamp], 0.5, 50.0))
        rows4.append(_hand_metrics(dense[stamp], g, filtered[stamp], 0.5, 50.0))
        valid = np.isfinite(g) & (g >= 0.5) & (g <= 50.0)
        oracle.append(_hand_metrics(np.full(g.shape, np.median(g[valid])), g, g, 0.5, 50.0))
    for key in METRIC_KEYS:
        assert report0[key] == pytest.approx(np.mean([r[key] for r in rows0]), rel=1e-9, abs=1e-12), key
        assert report0["oracle_median"][key] == pytest.approx(np.mean([r[key] for r in oracle]), rel=1e-9), key
        assert report4[key] == pytest.approx(np.mean([r[key] for r in rows4]), rel=1e-9, abs=1e-12), key
    assert report0["coverage"] == 1.0 and report4["coverage"] < 1.0
    # per-frame rows carry the same numbers
    for row, hand in zip(report0["frames"], rows0):
        assert row["l1_rel"] == pytest.approx(hand["l1_rel"], rel=1e-9)
    # one depth bin by hand: 1-2 m, frames with pixels there
    bin_rows = [
        _hand_metrics(dense[s], gt[s][::2, ::2], dense[s], 1.0, 2.0)
        for s in sorted(dense)
        if np.any((gt[s][::2, ::2] >= 1.0) & (gt[s][::2, ::2] < 2.0))
    ]
    (b12,) = [b for b in report0["depth_bins"] if (b["min_m"], b["max_m"]) == (1.0, 2.0)]
    assert b12["frames"] == len(bin_rows) > 0
    assert b12["l1_rel"] == pytest.approx(np.mean([r["l1_rel"] for r in bin_rows]), rel=1e-9)


def test_report_document_and_table(evaluated, tmp_path) -> None:
    _, result, _, report = evaluated[0.0]
    for key in (
        "frames_in",
        "frames_out",
        "frames_evaluated",
        *METRIC_KEYS,
        "method",
        "weights",
        "planes",
        "params",
        "averaging",
        "oracle_median",
        "depth_bins",
        "frames",
        "error_vs_depth",
    ):
        assert key in report, key
    assert report["averaging"] == "per-frame mean" and report["method"] == "planesweep"
    assert report["frames_in"] == 10 and report["frames_out"] == result.frames_out
    assert report["params"]["min_confidence"] == 0.0 and len(report["planes"]) == 12
    assert sum(report["dropped"].values()) == report["frames_in"] - report["frames_out"]
    assert [(b["min_m"], b["max_m"]) for b in report["depth_bins"]] == [(0.5, 1), (1, 2), (2, 4), (4, 8), (8, 50)]
    path = write_json(report, tmp_path / "m.json")
    assert json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"non-JSON {c}")) == report
    table = format_table(report)
    lines = table.splitlines()
    assert lines[0].startswith("method planesweep (weights: none); frames in 10")
    method_row = next(line for line in lines if line.startswith("planesweep "))
    assert f"{report['l1_rel']:8.3f}" in method_row
    assert any(
        line.startswith("oracle median") and f"{report['oracle_median']['l1_rel']:8.3f}" in line for line in lines
    )
    assert "8-50 m" not in table  # no GT there: the empty bin is left out of the table (null in the JSON)
    assert next(b for b in report["depth_bins"] if b["min_m"] == 8)["l1_rel"] is None


def test_evaluate_frame_on_analytic_maps() -> None:
    gt = np.array([[1.0, 2.0], [4.0, np.nan]])
    dense = np.array([[1.1, 2.0], [2.0, 3.0]], np.float32)
    published = np.array([[1.1, np.nan], [2.0, 3.0]], np.float32)
    m, oracle, oracle_depth, bins, _ = evaluate_frame(dense, published, gt, bins=((0.5, 1.5), (1.5, 3.0), (3.0, 50)))
    assert m.l1_rel == pytest.approx((0.1 + 0.0 + 0.5) / 3)
    assert m.coverage == pytest.approx(2 / 3) and m.num_pixels == 3
    assert oracle_depth == 2.0 and oracle.l1_rel == pytest.approx((1.0 + 0.0 + 0.5) / 3)
    assert bins[0].l1_rel == pytest.approx(0.1) and bins[1].coverage == 0.0 and bins[2].rmse == pytest.approx(2.0)
    assert evaluate_frame(dense, published, np.full((2, 2), np.nan))[0] is None


def test_collector_range_and_bins() -> None:
    assert MetricsCollector(0.3, 10.0).bins == ((0.3, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0), (8.0, 10.0))
    with pytest.raises(ConfigError, match="min_depth < max_depth"):
        MetricsCollector(2.0, 1.0)
