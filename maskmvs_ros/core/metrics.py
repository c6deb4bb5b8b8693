"""Depth error metrics (paper Sec. 4, "Error Metrics"), per frame and averaged.

With predicted depth ``d`` and ground truth ``g`` (metres) over the ``n``
pixels where the ground truth is valid (finite, inside ``[min_depth,
max_depth]``) and the prediction is finite and positive:

- ``l1_rel = mean(|d - g| / g)``
- ``l1_inv = mean(|1/d - 1/g|)`` (1/m)
- ``sc_inv = sqrt(mean(z^2) - mean(z)^2)``, ``z = log d - log g``
- ``abs_rel``: the same formula as ``l1_rel`` (Eigen et al.'s "Abs Rel"),
  reported under both names because both are in common use
- ``rmse = sqrt(mean((d - g)^2))`` (m)
- ``delta_1_25``: share of pixels with ``max(d/g, g/d) < 1.25``
- ``coverage``: share of valid-GT pixels where the prediction is finite
- ``scale_ratio = median(d / g)``: the frame's scale bias (1 = none, above 1
  = too deep); about 1 for the oracle median by construction

Averages over frames are means of the per-frame values ("per-frame mean").
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field

import numpy as np

from maskmvs_ros.errors import EstimatorError

__all__ = ["DepthMetrics", "compute_metrics", "average_metrics", "METRIC_KEYS", "valid_gt_mask"]

METRIC_KEYS: tuple[str, ...] = (
    "l1_rel",
    "l1_inv",
    "sc_inv",
    "abs_rel",
    "rmse",
    "delta_1_25",
    "coverage",
    "scale_ratio",
)


@dataclass(frozen=True)
class DepthMetrics:
    """Errors of one depth map against ground truth (see module docstring)."""

    l1_rel: float
    l1_inv: float
    sc_inv: float
    abs_rel: float
    rmse: float
    delta_1_25: float
    coverage: float
    scale_ratio: float
    num_pixels: int = field(default=0)

    def as_dict(self) -> dict[str, float]:
        """Plain dict (JSON friendly)."""
        return asdict(self)


def valid_gt_mask(gt_hw: np.ndarray, min_depth: float = 0.5, max_depth: float = 50.0) -> np.ndarray:
    """Pixels where ground truth is finite and inside ``[min_depth, max_depth]`` (m)."""
    g = np.asarray(gt_hw, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(g) & (g >= min_depth) & (g <= max_depth)


def compute_metrics(
    pred_hw: np.ndarray,
    gt_hw: np.ndarray,
    min_depth: float = 0.5,
    max_depth: float = 50.0,
) -> DepthMetrics | None:
    """Metrics of one predicted depth map (m) against ground truth (m).

    Returns None when no pixel has both valid ground truth and a finite
    positive prediction.
    """
    pred = np.asarray(pred_hw, dtype=np.float64)
    gt = np.asarray(gt_hw, dtype=np.float64)
    if pred.shape != gt.shape:
        raise EstimatorError(f"metrics: prediction shape {pred.shape} differs from ground truth shape {gt.shape}")
    if not 0 < min_depth < max_depth:
        raise EstimatorError(f"metrics: need 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
    gt_ok = valid_gt_mask(gt, min_depth, max_depth)
    with np.errstate(invalid="ignore"):
        both = gt_ok & np.isfinite(pred) & (pred > 0)
    n_gt = int(gt_ok.sum())
    n = int(both.sum())
    if n == 0:
        return None
    d = pred[both]
    g = gt[both]
    z = np.log(d) - np.log(g)
    rel = float(np.mean(np.abs(d - g) / g))
    ratio = np.maximum(d / g, g / d)
    return DepthMetrics(
        l1_rel=rel,
        l1_inv=float(np.mean(np.abs(1.0 / d - 1.0 / g))),
        sc_inv=float(np.sqrt(max(np.mean(z**2) - np.mean(z) ** 2, 0.0))),
        abs_rel=rel,
        rmse=float(np.sqrt(np.mean((d - g) ** 2))),
        delta_1_25=float(np.mean(ratio < 1.25)),
        coverage=n / n_gt,
        scale_ratio=float(np.median(d / g)),
        num_pixels=n,
    )


def average_metrics(rows: Iterable[DepthMetrics | Mapping[str, float] | None]) -> dict[str, float]:
    """Per-frame mean of every metric over ``rows`` (frames with None skipped)."""
    dicts = [r.as_dict() if isinstance(r, DepthMetrics) else dict(r) for r in rows if r is not None]
    if not dicts:
        return {k: float("nan") for k in METRIC_KEYS}
    return {k: float(np.mean([r[k] for r in dicts])) for k in METRIC_KEYS}
