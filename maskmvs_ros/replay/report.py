"""Replay metrics: per frame, averaged, split by depth bins, against the oracle median.

:class:`MetricsCollector` is a replay observer. For every published frame
with ground truth it evaluates the *dense* network depth at the published
resolution (``DepthOutput.dense_depth_hw``) against the ground truth reduced
to that resolution by nearest neighbour, with :func:`maskmvs_ros.core.metrics.compute_metrics`
over GT inside ``[min_depth, max_depth]`` m. ``coverage`` is the share of
valid-GT pixels that the *published* (confidence-filtered) depth keeps.

The same frames also get the *oracle median*: each frame's GT median as a
constant depth map, the reference a trained method has to beat. Depth bins
(default 0.5-1, 1-2, 2-4, 4-8, 8-50 m, lower edge inclusive) evaluate the
pixels whose GT falls in each bin. Averages are per-frame means over the
frames that have pixels (in that bin). The error-vs-depth curve pools pixels
over all frames in log-spaced GT bins.

:func:`build_report` makes the ``--metrics`` JSON document and
:func:`format_table` the printed table.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from maskmvs_ros.atomic import atomic_output
from maskmvs_ros.core.metrics import METRIC_KEYS, DepthMetrics, average_metrics, compute_metrics, valid_gt_mask
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.replay.harness import FrameOutcome, ReplayResult

__all__ = [
    "DEFAULT_DEPTH_BINS_M",
    "FrameEvaluation",
    "MetricsCollector",
    "reduce_gt",
    "evaluate_frame",
    "build_report",
    "format_table",
    "write_json",
]

DEFAULT_DEPTH_BINS_M: tuple[tuple[float, float], ...] = ((0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0), (8.0, 50.0))
_CURVE_BINS = 24


def reduce_gt(gt_hw: np.ndarray, shape_hw: tuple[int, int]) -> np.ndarray:
    """Ground truth (m) resized to ``shape_hw`` by nearest neighbour (NaN kept)."""
    gt_hw = np.asarray(gt_hw, dtype=np.float32)
    if gt_hw.shape == tuple(shape_hw):
        return gt_hw
    h, w = shape_hw
    return cv2.resize(gt_hw, (w, h), interpolation=cv2.INTER_NEAREST)


@dataclasses.dataclass(frozen=True)
class FrameEvaluation:
    """Metrics of one frame: the method, the oracle median, and per depth bin (None = no pixels)."""

    index: int
    stamp_ns: int
    metrics: DepthMetrics | None
    oracle: DepthMetrics | None
    oracle_depth_m: float
    bins: tuple[DepthMetrics | None, ...]
    oracle_bins: tuple[DepthMetrics | None, ...]


def _with_coverage(m: DepthMetrics | None, valid_hw: np.ndarray, published_hw: np.ndarray) -> DepthMetrics | None:
    if m is None:
        return None
    n = int(valid_hw.sum())
    kept = int((valid_hw & np.isfinite(published_hw)).sum())
    return dataclasses.replace(m, coverage=kept / n if n else float("nan"))


def evaluate_frame(
    dense_hw: np.ndarray,
    published_hw: np.ndarray,
    gt_small_hw: np.ndarray,
    min_depth: float = 0.5,
    max_depth: float = 50.0,
    bins: Sequence[tuple[float, float]] = DEFAULT_DEPTH_BINS_M,
) -> tuple[DepthMetrics | None, DepthMetrics | None, float, list, list]:
    """(metrics, oracle, oracle depth m, bin metrics, oracle bin metrics) of one frame.

    ``dense_hw`` and ``published_hw`` are the predictions (m) and ``gt_small_hw``
    the ground truth (m) at the same resolution.
    """
    gt = np.asarray(gt_small_hw, dtype=np.float64)
    valid = valid_gt_mask(gt, min_depth, max_depth)
    if not valid.any():
        return None, None, float("nan"), [None] * len(bins), [None] * len(bins)
    oracle_depth = float(np.median(gt[valid]))
    oracle_hw = np.full(gt.shape, oracle_depth)
    metrics = _with_coverage(compute_metrics(dense_hw, gt, min_depth, max_depth), valid, published_hw)
    oracle = compute_metrics(oracle_hw, gt, min_depth, max_depth)
    per_bin: list[DepthMetrics | None] = []
    oracle_bin: list[DepthMetrics | None] = []
    for lo, hi in bins:
        with np.errstate(invalid="ignore"):
            in_bin = valid & (gt >= lo) & (gt < hi)
        if not in_bin.any():
            per_bin.append(None)
            oracle_bin.append(None)
            continue
        gt_bin = np.where(in_bin, gt, np.nan)
        per_bin.append(_with_coverage(compute_metrics(dense_hw, gt_bin, lo, hi), in_bin, published_hw))
        oracle_bin.append(compute_metrics(oracle_hw, gt_bin, lo, hi))
    return metrics, oracle, oracle_depth, per_bin, oracle_bin


class MetricsCollector:
    """Replay observer collecting :class:`FrameEvaluation` rows (see the module docstring).

    Args:
        min_depth, max_depth: GT range evaluated, m.
        bins: depth bins ``(lo, hi)`` in m; clipped to the GT range.
    """

    def __init__(
        self,
        min_depth: float = 0.5,
        max_depth: float = 50.0,
        bins: Sequence[tuple[float, float]] = DEFAULT_DEPTH_BINS_M,
    ) -> None:
        if not 0 < min_depth < max_depth:
            raise ConfigError(f"GT depth range: need 0 < min_depth < max_depth m, got {min_depth}, {max_depth}")
        self.min_depth, self.max_depth = float(min_depth), float(max_depth)
        bins = sorted(bins)
        if bins and self.min_depth < bins[0][0]:
            bins.insert(0, (self.min_depth, bins[0][0]))
        if bins and self.max_depth > bins[-1][1]:
            bins.append((bins[-1][1], self.max_depth))
        self.bins = tuple(
            (max(lo, self.min_depth), min(hi, self.max_depth))
            for lo, hi in bins
            if min(hi, self.max_depth) > max(lo, self.min_depth)
        )
        self.rows: list[FrameEvaluation] = []
        self.frames_with_gt = 0
        self.curve_edges_m = np.geomspace(self.min_depth, self.max_depth, _CURVE_BINS + 1)
        n = _CURVE_BINS
        self._curve = {k: np.zeros(n) for k in ("pixels", "abs_rel", "oracle_abs_rel", "abs_m")}

    def __call__(self, outcome: FrameOutcome) -> None:
        """Add the metrics of one frame (frames without output or GT are skipped)."""
        if outcome.output is None or outcome.gt_depth_hw is None:
            return
        self.frames_with_gt += 1
        out = outcome.output
        gt = reduce_gt(outcome.gt_depth_hw, out.dense_depth_hw.shape).astype(np.float64)
        metrics, oracle, oracle_depth, per_bin, oracle_bin = evaluate_frame(
            out.dense_depth_hw, out.depth_hw, gt, self.min_depth, self.max_depth, self.bins
        )
        if metrics is None:
            return
        self.rows.append(
            FrameEvaluation(
                outcome.index, outcome.stamp_ns, metrics, oracle, oracle_depth, tuple(per_bin), tuple(oracle_bin)
            )
        )
        d = out.dense_depth_hw.astype(np.float64)
        with np.errstate(invalid="ignore"):
            ok = valid_gt_mask(gt, self.min_depth, self.max_depth) & np.isfinite(d) & (d > 0)
        g, p = gt[ok], d[ok]
        idx = np.clip(np.searchsorted(self.curve_edges_m, g, side="right") - 1, 0, _CURVE_BINS - 1)
        c = self._curve
        c["pixels"] += np.bincount(idx, minlength=_CURVE_BINS)
        c["abs_rel"] += np.bincount(idx, np.abs(p - g) / g, _CURVE_BINS)
        c["abs_m"] += np.bincount(idx, np.abs(p - g), _CURVE_BINS)
        c["oracle_abs_rel"] += np.bincount(idx, np.abs(oracle_depth - g) / g, _CURVE_BINS)

    def curve(self) -> dict[str, list[float]]:
        """Pooled error vs GT depth: bin edges (m), pixels, mean abs_rel, mean |error| (m), oracle abs_rel."""
        c = self._curve
        n = np.maximum(c["pixels"], 1)
        empty = c["pixels"] == 0
        mean = {k: np.where(empty, np.nan, c[k] / n) for k in ("abs_rel", "abs_m", "oracle_abs_rel")}
        return {
            "edges_m": self.curve_edges_m.tolist(),
            "pixels": c["pixels"].astype(int).tolist(),
            **{k: v.tolist() for k, v in mean.items()},
        }


def _bin_rows(rows: list[FrameEvaluation], bins: Sequence[tuple[float, float]], oracle: bool) -> list[dict[str, Any]]:
    out = []
    for k, (lo, hi) in enumerate(bins):
        got = [m for r in rows if (m := (r.oracle_bins if oracle else r.bins)[k]) is not None]
        out.append(
            {
                "min_m": lo,
                "max_m": hi,
                "frames": len(got),
                "pixels": int(sum(m.num_pixels for m in got)),
                **average_metrics(got),
            }
        )
    return out


def _clean(value: Any) -> Any:
    """NaN / inf -> None, numpy scalars -> Python, recursively (strict JSON)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, Path):
        return str(value)
    return value


def build_report(
    result: ReplayResult, metrics: MetricsCollector | None = None, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The ``--metrics`` JSON document (NaN written as null); deterministic for a given run."""
    rows = metrics.rows if metrics is not None else []
    report: dict[str, Any] = {
        "input": str(result.input_path),
        "output": str(result.output_path),
        "method": result.method,
        "weights": result.weights,
        "planes": result.planes_m,
        "network_hw": list(result.network_hw),
        "params": result.params,
        "averaging": "per-frame mean",
        "interrupted": result.interrupted,
        "frames_in": result.frames_in,
        "frames_out": result.frames_out,
        "frames_evaluated": len(rows),
        "dropped": {reason.value: n for reason, n in sorted(result.drops.items(), key=lambda kv: kv[0].value)},
        "dropped_detail": dict(sorted(result.drop_details.items())),
        "bad_messages": {kind.value: n for kind, n in sorted(result.bad_messages.items(), key=lambda kv: kv[0].value)},
        "undecodable_messages": [
            {"topic": b.topic, "log_time_ns": b.log_time_ns, "reason": b.reason} for b in result.undecodable
        ],
        "stopped": result.stopped,
        **average_metrics([r.metrics for r in rows]),
    }
    if metrics is not None:
        report["gt_depth_range_m"] = [metrics.min_depth, metrics.max_depth]
        report["frames_with_gt"] = metrics.frames_with_gt
        report["depth_bins"] = _bin_rows(rows, metrics.bins, oracle=False)
        report["oracle_median"] = {
            "description": "each frame's GT median as a constant depth map",
            **average_metrics([r.oracle for r in rows]),
            "depth_bins": _bin_rows(rows, metrics.bins, oracle=True),
        }
        report["error_vs_depth"] = metrics.curve()
        report["frames"] = [
            {
                "index": r.index,
                "stamp_ns": r.stamp_ns,
                **cast(DepthMetrics, r.metrics).as_dict(),
                "oracle_median": {"depth_m": r.oracle_depth_m, **(r.oracle.as_dict() if r.oracle else {})},
            }
            for r in rows
        ]
    report.update(extra or {})
    return _clean(report)


def write_json(report: dict[str, Any], path: str | Path) -> Path:
    """Write ``report`` as indented strict JSON; returns the path."""
    path = Path(path)
    text = json.dumps(report, indent=2, allow_nan=False) + "\n"
    with atomic_output(path) as tmp:
        tmp.write_text(text)
    return path


def _cells(row: dict[str, Any]) -> str:
    def fmt(v: Any) -> str:
        return f"{v:8.3f}" if isinstance(v, (int, float)) and v is not None else f"{'-':>8}"

    return "".join(fmt(row.get(k)) for k in METRIC_KEYS)


def format_table(report: dict[str, Any]) -> str:
    """A plain-text table of the report (method, oracle median, depth bins, drops)."""
    weights = report.get("weights") or "none"
    lines = [
        f"method {report['method']} (weights: {weights}); frames in {report['frames_in']}, "
        f"out {report['frames_out']}, evaluated {report['frames_evaluated']} (per-frame mean)"
        + (" [interrupted]" if report.get("interrupted") else ""),
    ]
    dropped = report.get("dropped") or {}
    if dropped:
        details = report.get("dropped_detail") or {}
        lines.append(
            "dropped: "
            + ", ".join(
                f"{reason} {n}"
                + (
                    " ("
                    + ", ".join(f"{k.split('/', 1)[1]} {v}" for k, v in details.items() if k.startswith(reason + "/"))
                    + ")"
                    if any(k.startswith(reason + "/") for k in details)
                    else ""
                )
                for reason, n in dropped.items()
            )
        )
    if "oracle_median" not in report:
        return "\n".join(lines)
    header = f"{'':22s}{'frames':>7s}" + "".join(
        f"{k:>8s}" for k in ("l1_rel", "l1_inv", "sc_inv", "abs_rel", "rmse", "d<1.25", "cover", "scale")
    )
    lines += [header, "-" * len(header)]
    lines.append(f"{report['method'][:22]:22s}{report['frames_evaluated']:7d}{_cells(report)}")
    oracle = report["oracle_median"]
    lines.append(f"{'oracle median':22s}{report['frames_evaluated']:7d}{_cells(oracle)}")
    for row, orow in zip(report.get("depth_bins", []), oracle.get("depth_bins", [])):
        if not row["frames"]:
            continue
        label = f"  {row['min_m']:g}-{row['max_m']:g} m"
        lines.append(f"{label:22s}{row['frames']:7d}{_cells(row)}")
        lines.append(f"{'    oracle':22s}{orow['frames']:7d}{_cells(orow)}")
    lines.append(
        "l1_inv in 1/m, rmse in m; cover = share of valid-GT pixels with published depth; "
        "scale = median depth / GT (1 = no scale bias)"
    )
    return "\n".join(lines)
