"""Depth-plane sets: uniform in inverse depth, uniform in log depth, or histogram-based (paper Sec. 3.1, 4.1).

All depths are metres along the reference camera's optical axis. Plane sets
are stored as YAML (``planes: [...]`` plus provenance) and loaded with
``yaml.safe_load``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import yaml

from maskmvs_ros.atomic import atomic_output
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.yamlio import load_yaml

__all__ = [
    "inverse_depth_planes",
    "log_depth_planes",
    "is_log_spaced",
    "spacing_of",
    "DepthHistogram",
    "histogram_planes",
    "load_planes",
    "save_planes",
    "PAPER_HIST16_M",
    "check_planes",
    "AdaptivePlanes",
]

PAPER_HIST16_M: tuple[float, ...] = (
    1.116, 1.354, 1.596, 1.836, 2.078, 2.375, 2.727, 3.152,
    3.701, 4.523, 5.426, 6.289, 8.023, 11.766, 17.859, 25.703,
)  # fmt: skip
"""The paper's 16 histogram planes (metres), from its Fig. 4(a)."""


def check_planes(depths_m: Iterable[float], name: str = "planes") -> np.ndarray:
    """Return plane depths as a float64 array, or raise :class:`ConfigError`.

    Planes must be finite, positive and strictly increasing, at least two.
    """
    try:
        d = np.asarray(list(depths_m), dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{name}: expected a list of plane depths in m, got {depths_m!r}") from err
    if d.ndim != 1 or d.size < 2:
        raise ConfigError(f"{name}: need at least 2 plane depths, got {d.tolist()}")
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise ConfigError(f"{name}: plane depths must be finite and > 0 m, got {d.tolist()}")
    if np.any(np.diff(d) <= 0):
        raise ConfigError(f"{name}: plane depths must be strictly increasing, got {d.tolist()}")
    return d


def _check_range(d_min: float, d_max: float, num_planes: int) -> None:
    """Raise ConfigError unless ``num_planes >= 2`` and ``0 < d_min < d_max`` (m), both finite."""
    if num_planes < 2:
        raise ConfigError(f"num_planes: need at least 2, got {num_planes}")
    if not (np.isfinite(d_min) and np.isfinite(d_max)) or d_min <= 0 or d_max <= d_min:
        raise ConfigError(f"depth range: need 0 < d_min < d_max, got d_min={d_min}, d_max={d_max}")


def inverse_depth_planes(d_min: float, d_max: float, num_planes: int = 16) -> np.ndarray:
    """Planes uniform in inverse depth, nearest first (paper Sec. 4.1).

    ``1/d_i = (1/d_min - 1/d_max) * i / (D - 1) + 1/d_max`` for i = 0..D-1; the
    result is sorted so that index 0 is the nearest plane (``d_min``).
    """
    _check_range(d_min, d_max, num_planes)
    i = np.arange(num_planes, dtype=np.float64)
    inv = (1.0 / d_min - 1.0 / d_max) * i / (num_planes - 1) + 1.0 / d_max
    return np.sort(1.0 / inv)


def log_depth_planes(d_min: float, d_max: float, num_planes: int = 16) -> np.ndarray:
    """Planes uniform in log depth (a geometric series), nearest first, in metres.

    ``d_i = d_min (d_max / d_min)^(i / (D - 1))`` for i = 0..D-1: every plane is the
    same factor deeper than the one before, so the relative depth step (what L1-rel
    measures) is the same everywhere, where uniform inverse depth leaves its last gap
    ``d_max / d_{D-2}`` wide (4.41-10 m for 16 planes over 0.5-10 m).
    """
    _check_range(d_min, d_max, num_planes)
    return np.geomspace(d_min, d_max, num_planes)


def is_log_spaced(depths_m: Iterable[float], rtol: float = 1e-4) -> bool:
    """Whether a plane set (m, nearest first) is uniform in log depth (all neighbour ratios equal within ``rtol``)."""
    steps = np.diff(np.log(np.asarray(list(depths_m), dtype=np.float64)))
    return bool(steps.size > 0 and np.allclose(steps, steps.mean(), rtol=rtol, atol=0.0))


def spacing_of(depths_m: Iterable[float]) -> Callable[[float, float, int], np.ndarray]:
    """The generator of a plane set's spacing (new planes of the same kind over another range).

    :func:`log_depth_planes` for a log-uniform set, else :func:`inverse_depth_planes`.
    """
    return log_depth_planes if is_log_spaced(depths_m) else inverse_depth_planes


class DepthHistogram:
    """Normalised depth histogram ``p`` and cumulative histogram ``P`` over [0, d_max].

    Accumulate depth maps (metres; non-finite and non-positive values are
    ignored) with :meth:`add`, then invert the cumulative histogram with
    :meth:`quantile`. Bins are uniform on [0, d_max] (paper: 200 bins).
    """

    def __init__(self, d_max: float = 100.0, bins: int = 200) -> None:
        if bins < 2:
            raise ConfigError(f"bins: need at least 2, got {bins}")
        if not np.isfinite(d_max) or d_max <= 0:
            raise ConfigError(f"d_max: must be finite and > 0 m, got {d_max}")
        self.edges = np.linspace(0.0, d_max, bins + 1)
        self.counts = np.zeros(bins, dtype=np.int64)

    def add(self, depth: np.ndarray) -> None:
        """Add the valid depths of one depth map (metres) to the histogram."""
        d = np.asarray(depth, dtype=np.float64).ravel()
        d = d[np.isfinite(d) & (d > 0) & (d <= self.edges[-1])]
        self.counts += np.histogram(d, bins=self.edges)[0]

    @property
    def total(self) -> int:
        """Number of depth samples accumulated."""
        return int(self.counts.sum())

    def cdf(self) -> np.ndarray:
        """``P`` at the bin edges (length bins + 1, from 0 to 1)."""
        if self.total == 0:
            raise ConfigError("depth histogram is empty: no valid depths were added")
        return np.concatenate([[0.0], np.cumsum(self.counts) / self.total])

    def quantile(self, theta: np.ndarray) -> np.ndarray:
        """``P^-1(theta)`` by linear interpolation within bins (metres).

        ``P`` is piecewise linear (mass spread evenly inside each bin), so the
        inverse interpolates inside the bin that holds ``theta``; empty bins
        (flat runs of ``P``) get no quantile. ``theta = 0`` maps to the lower
        edge of the first non-empty bin, ``theta = 1`` to the upper edge of the
        last one.
        """
        cdf = self.cdf()
        t = np.clip(np.asarray(theta, dtype=np.float64), 0.0, 1.0)
        # Bin j-1 (edges j-1, j) is the first whose upper cdf exceeds theta.
        j = np.searchsorted(cdf, t, side="right")
        top = j > self.counts.size  # theta == 1: the last bin that reaches 1
        j = np.where(top, np.searchsorted(cdf, 1.0, side="left"), j)
        lo_c, hi_c = cdf[j - 1], cdf[j]
        frac = np.where(top, 1.0, (t - lo_c) / np.where(hi_c > lo_c, hi_c - lo_c, 1.0))
        return self.edges[j - 1] + frac * (self.edges[j] - self.edges[j - 1])


def histogram_planes(
    histogram: DepthHistogram,
    num_planes: int = 16,
    theta_min: float = 0.1,
    theta_max: float = 1.0,
) -> np.ndarray:
    """Planes uniform in the depth distribution (paper Sec. 4.1).

    ``theta_i = theta_min + (theta_max - theta_min) * i / D`` and
    ``d_i = P^-1(theta_i)`` for i = 0..D-1 (metres, increasing).
    """
    if num_planes < 2:
        raise ConfigError(f"num_planes: need at least 2, got {num_planes}")
    if not 0.0 <= theta_min < theta_max <= 1.0:
        raise ConfigError(f"theta range: need 0 <= theta_min < theta_max <= 1, got {theta_min}, {theta_max}")
    theta = theta_min + (theta_max - theta_min) * np.arange(num_planes) / num_planes
    d = histogram.quantile(theta)
    # Keep planes strictly increasing even if the distribution has atoms.
    for i in range(1, d.size):
        d[i] = max(d[i], d[i - 1] * (1.0 + 1e-6))
    return d


def load_planes(path: str | os.PathLike[str]) -> np.ndarray:
    """Load a plane-set YAML (key ``planes``, metres)."""
    p = Path(path)
    data = load_yaml(p, "planes file")
    if "planes" not in data:
        raise ConfigError(f"planes file {str(p)!r}: expected a mapping with key 'planes'")
    return check_planes(data["planes"], name=f"planes file {str(p)!r}")


def save_planes(
    path: str | os.PathLike[str], depths_m: np.ndarray, overwrite: bool = False, **provenance: object
) -> None:
    """Write a plane-set YAML atomically; refuse to clobber unless ``overwrite``."""
    p = Path(path)
    if p.exists() and not overwrite:
        raise ConfigError(f"output {str(p)!r} exists; pass --overwrite to replace it")
    d = check_planes(depths_m)
    doc = {"planes": [round(float(x), 6) for x in d], "units": "m", **provenance}
    with atomic_output(p) as tmp:
        tmp.write_text(yaml.safe_dump(doc, sort_keys=False))


class AdaptivePlanes:
    """Planes that follow the scene's scale: each frame's come from the previous frame's depth.

    ``planes: adaptive``. The set keeps the shape of ``initial_m`` (the spacing
    the networks were trained with) and is scaled so that the last depth map's
    median sits at the planes' geometric centre ``sqrt(d_0 d_{D-1})``. A scene
    at s times a room's size then gets planes at s times the room's, which the
    plane-relative output (:mod:`maskmvs_ros.core.plane_units`) reads exactly as the
    room (scale equivariance), so the learnt depth prior of the training rooms
    no longer biases the scale. From a wrong start it converges in a few frames
    (measured with the shipped weights: 4 frames from 4x too deep or 3x too
    shallow). Re-shaping the planes by histogram matching (the paper's future
    work) is not stable with weights trained on one plane spacing: it narrows
    them frame by frame. :meth:`reset` (tracking loss, keyframe reset) returns
    to ``initial_m``. Depths in metres.
    """

    def __init__(
        self, initial_m: np.ndarray, min_valid: float = 0.05, scale_range: tuple[float, float] = (0.01, 100.0)
    ) -> None:
        self.initial_m = check_planes(initial_m, "adaptive initial planes")
        self.centre_m = float(np.sqrt(self.initial_m[0] * self.initial_m[-1]))
        self.min_valid, self.scale_range = min_valid, scale_range
        self.current_m = self.initial_m.copy()

    def reset(self) -> None:
        """Back to the initial planes."""
        self.current_m = self.initial_m.copy()

    def update(self, depth_hw: np.ndarray) -> np.ndarray:
        """Planes for the next frame from this frame's depth map (m); returns them."""
        d = np.asarray(depth_hw, dtype=np.float64)
        valid = d[np.isfinite(d) & (d > 0)]
        if valid.size < self.min_valid * d.size:
            return self.current_m
        scale = float(np.clip(np.median(valid) / self.centre_m, *self.scale_range))
        self.current_m = self.initial_m * scale
        return self.current_m
