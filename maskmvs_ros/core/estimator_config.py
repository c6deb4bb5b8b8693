"""Typed configuration: the model (stored in weights metadata) and the estimator.

Configs are dataclasses filled from ``yaml.safe_load`` dictionaries (nothing
is unpickled); unknown keys and bad values raise :class:`ConfigError` naming
the key and the value.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from maskmvs_ros.core.networks.masknet import MASKNET_COSTS
from maskmvs_ros.core.planes import PAPER_HIST16_M, check_planes, inverse_depth_planes, load_planes, log_depth_planes
from maskmvs_ros.core.precision import Precision
from maskmvs_ros.core.scale_fit import is_gain_ref, is_window
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.yamlio import load_yaml

__all__ = [
    "Method",
    "PhotoCost",
    "ThreadMode",
    "ModelConfig",
    "EstimatorConfig",
    "from_dict",
    "parse_enum",
    "load_yaml",
    "resolve_planes",
]

T = TypeVar("T")
E = TypeVar("E", bound=enum.Enum)


class Method(str, enum.Enum):
    """Depth estimation method."""

    MASKMVS = "maskmvs"
    PLANESWEEP = "planesweep"


class PhotoCost(str, enum.Enum):
    """Photometric matching cost of the classical plane sweep."""

    ZNCC = "zncc"
    SAD = "sad"


class ThreadMode(str, enum.Enum):
    """How the estimator spreads a frame over CPU threads.

    ``neighbours``: each neighbour's warp and MaskNet pass runs as its own task
    on a pool of ``threads`` threads, every torch op single-threaded; the
    output bytes do not depend on the thread count, and a busy core slows
    only its task. ``ops``: one batched pass, torch's own multi-threaded ops
    (OpenMP). ``auto``: ``neighbours`` for ``maskmvs`` on a CPU, else ``ops``.
    """

    AUTO = "auto"
    NEIGHBOURS = "neighbours"
    OPS = "ops"


@dataclass
class ModelConfig:
    """Everything needed to rebuild a trained MaskMVS model (weights metadata).

    Attributes:
        planes_m: plane depths (m), nearest first.
        masknet_width / dispnet_width: channel multipliers (1.0 = paper).
        height / width: network resolution in pixels (training resolution).
        normalisation: input normalisation; ``per_image`` = per-channel
            zero-mean unit-variance per image.
        min_depth_m / max_depth_m: clamp range of the output depth (m).
        plane_set: provenance of the planes (``histogram``, ``inverse``, ``log``, ``paper`` or the
            planes YAML path they were trained with); weights whose planes are uniform in log depth
            start ``planes: adaptive`` uniform in log depth, others uniform in inverse depth.
        masknet_pad_multiple: MaskNet pads its input to a multiple of this (px);
            32 is all its five stride-2 stages need, but weights trained with 64
            (every weights file before this key existed) lose accuracy without it.
        masknet_cost: extra MaskNet input per plane; ``none`` (every weights
            file before this key existed) or ``absdiff``: the mean over RGB of
            ``|reference - warped|`` (normalised units), one channel per plane.
    """

    planes_m: list[float] = field(default_factory=lambda: list(PAPER_HIST16_M))
    masknet_width: float = 0.25
    dispnet_width: float = 0.25
    height: int = 240
    width: int = 320
    normalisation: str = "per_image"
    min_depth_m: float = 0.1
    max_depth_m: float = 100.0
    plane_set: str = "paper"
    masknet_pad_multiple: int = 64
    masknet_cost: str = "none"

    def validate(self) -> ModelConfig:
        """Raise :class:`ConfigError` on a bad value; return self."""
        if isinstance(self.planes_m, (str, bytes)) or not hasattr(self.planes_m, "__iter__"):
            raise ConfigError(f"model.planes_m: expected a list of depths in m, got {self.planes_m!r}")
        # A plain list of floats, so the config stays JSON friendly and comparable.
        self.planes_m = [float(x) for x in check_planes(self.planes_m, "model.planes_m")]
        for name in ("masknet_width", "dispnet_width", "min_depth_m", "max_depth_m"):
            _check_real(self, name, "model.")
        for name in ("masknet_width", "dispnet_width"):
            v = getattr(self, name)
            if not 0 < v <= 4:
                raise ConfigError(f"model.{name}: must be in (0, 4], got {v}")
        for name in ("height", "width"):
            v = getattr(self, name)
            if not isinstance(v, int) or not 16 <= v <= 4096:
                raise ConfigError(f"model.{name}: must be an integer in [16, 4096] px, got {v!r}")
        m = self.masknet_pad_multiple
        if isinstance(m, bool) or not isinstance(m, int) or m < 32 or m % 32:
            raise ConfigError(f"model.masknet_pad_multiple: must be a positive multiple of 32 px, got {m!r}")
        if self.masknet_cost not in MASKNET_COSTS:
            known = ", ".join(MASKNET_COSTS)
            raise ConfigError(f"model.masknet_cost: expected one of {known}, got {self.masknet_cost!r}")
        if self.normalisation != "per_image":
            raise ConfigError(f"model.normalisation: only 'per_image' is supported, got {self.normalisation!r}")
        if not 0 < self.min_depth_m < self.max_depth_m:
            raise ConfigError(
                f"model depth clamp: need 0 < min_depth_m < max_depth_m, got {self.min_depth_m}, {self.max_depth_m}"
            )
        return self

    @property
    def num_planes(self) -> int:
        """D, the number of planes."""
        return len(self.planes_m)


@dataclass
class EstimatorConfig:
    """How the estimator runs (shared by node, replay, demo and bench).

    Attributes:
        method: ``maskmvs`` (networks) or ``planesweep`` (classical, no weights).
        weights: safetensors path; empty = the shipped default weights.
        device: ``auto | cpu | cuda | cuda:N``.
        height / width: network resolution (px); 0 = the weights' resolution
            (``maskmvs``) or 240 x 320 (``planesweep``).
        planes: the plane set swept: ``auto`` (the weights' own planes for
            ``maskmvs``, ``inverse`` for ``planesweep``), ``inverse`` (uniform
            in inverse depth over ``plane_min/max_depth_m``), ``log`` (uniform in
            log depth over that range), ``adaptive`` (each frame's planes from the
            previous frame's depth, starting from the weights' spacing over that
            range: ``log`` for weights whose planes are uniform in log depth, else,
            and for ``planesweep``, ``inverse``;
            see :class:`~maskmvs_ros.core.planes.AdaptivePlanes`),
            ``paper`` or a path to a planes YAML. ``maskmvs`` reads its output
            relative to the planes (:mod:`maskmvs_ros.core.plane_units`), so any set
            with the weights' plane count works.
        plane_min_depth_m / plane_max_depth_m: range (m) for ``inverse``, ``log`` and ``adaptive``.
        num_planes: plane count for ``planesweep`` (``maskmvs`` uses its weights' count).
        cost / window: plane-sweep photometric cost and window size (px, odd).
        threads: CPU threads (0 = torch default, the core count).
        thread_mode: how a frame uses them (:class:`ThreadMode`).
        precision: network precision for ``maskmvs``, ``auto | fp32 | bf16 | fp16``
            (:mod:`maskmvs_ros.core.precision`; ``auto``: bf16 on a CPU with bf16
            matrix units, fp16 on CUDA, fp32 otherwise).
        compile: ``torch.compile`` the networks for the fixed network size
            (on CUDA with CUDA graphs); the first frames pay the compilation.
        scale_fit: the photometric scale fit
            (:mod:`maskmvs_ros.core.scale_fit`): the largest factor on depth
            searched either way (default 1.6: 0.625-1.6); 0 = off.
        scale_fit_rows, scale_fit_cols: the scale fit's grid of cells, each
            with its own factor, moved towards the frame's by its evidence
            (default 6 x 8; 1 x 1: one factor per frame).
        scale_fit_prior_px: a cell's evidence at which its own factor counts
            half against the frame's (default 50): its scored pixels, each
            weighted by the cell's gain (the relative drop of its error from
            the frame's factor to its own minimum) over ``scale_fit_gain_ref``.
        scale_fit_gain_ref: the gain at which a cell's scored pixels count at
            face value (default 0.1; 0: each counts 1 whatever the gain, as in
            sessions 16-17).
        scale_fit_window: the scale fit's local normalisation window (px at
            network size, odd; default 9; 0 = off: the per-image normalised
            images as they are), which makes its photometric error blind to
            exposure, gain and vignetting changes between the views.
        scale_fit_contrast_floor: the least local contrast of that
            normalisation, in per-image standard deviations (default 0.03).
        scale_fit_min_gain: the least relative drop of the error from
            factor 1 that counts as a fit, for the frame and for each cell
            (default 0.04; session 16's per-image error used 0.02).
        test_time_flip: also run the method on the left-right mirrored views
            (:func:`~maskmvs_ros.core.estimator.mirror_view`: K and poses mirrored) and
            average inverse depth, masks and confidence with the mirror image of
            that output; about twice the network time.
    """

    method: Method = Method.MASKMVS
    weights: str = ""
    device: str = "auto"
    height: int = 0
    width: int = 0
    planes: str = "auto"
    plane_min_depth_m: float = 0.5
    plane_max_depth_m: float = 10.0
    num_planes: int = 16
    cost: PhotoCost = PhotoCost.ZNCC
    window: int = 7
    threads: int = 0
    thread_mode: ThreadMode = ThreadMode.AUTO
    precision: Precision = Precision.AUTO
    compile: bool = False
    scale_fit: float = 1.6
    scale_fit_rows: int = 6
    scale_fit_cols: int = 8
    scale_fit_prior_px: float = 50.0
    scale_fit_gain_ref: float = 0.1
    scale_fit_window: int = 9
    scale_fit_contrast_floor: float = 0.03
    scale_fit_min_gain: float = 0.04
    test_time_flip: bool = False

    def validate(self) -> EstimatorConfig:
        """Coerce enums, raise :class:`ConfigError` on a bad value; return self."""
        self.method = parse_enum(Method, self.method, "method")
        self.precision = parse_enum(Precision, self.precision, "precision")
        self.cost = parse_enum(PhotoCost, self.cost, "cost")
        self.thread_mode = parse_enum(ThreadMode, self.thread_mode, "thread_mode")
        for name in ("weights", "device", "planes"):
            if not isinstance(getattr(self, name), str):
                raise ConfigError(f"{name}: expected a string, got {getattr(self, name)!r}")
        if self.planes not in PLANE_SPECS and not self.planes.endswith((".yaml", ".yml")):
            raise ConfigError(
                f"planes: expected one of {', '.join(PLANE_SPECS)} or a planes .yaml path, got {self.planes!r}"
            )
        for name in (
            "plane_min_depth_m",
            "plane_max_depth_m",
            "scale_fit",
            "scale_fit_prior_px",
            "scale_fit_gain_ref",
            "scale_fit_contrast_floor",
            "scale_fit_min_gain",
        ):
            _check_real(self, name)
        if self.scale_fit != 0 and not 1.05 <= self.scale_fit <= 4.0:
            raise ConfigError(f"scale_fit: must be 0 (off) or a factor in [1.05, 4], got {self.scale_fit!r}")
        for name in ("scale_fit_rows", "scale_fit_cols"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 64:
                raise ConfigError(f"{name}: must be an integer in [1, 64] cells, got {v!r}")
        if not 1.0 <= self.scale_fit_prior_px <= 1e6:
            raise ConfigError(f"scale_fit_prior_px: must be a pixel count in [1, 1e6], got {self.scale_fit_prior_px!r}")
        if not is_gain_ref(self.scale_fit_gain_ref):
            raise ConfigError(
                f"scale_fit_gain_ref: must be 0 (off) or a relative drop in [0.001, 1], got {self.scale_fit_gain_ref!r}"
            )
        if not is_window(self.scale_fit_window):
            raise ConfigError(
                f"scale_fit_window: must be 0 (off) or an odd integer in [3, 63] px, got {self.scale_fit_window!r}"
            )
        if not 1e-4 <= self.scale_fit_contrast_floor <= 10.0:
            raise ConfigError(
                f"scale_fit_contrast_floor: must be in [1e-4, 10] (per-image standard deviations), "
                f"got {self.scale_fit_contrast_floor!r}"
            )
        if not 0.0 <= self.scale_fit_min_gain <= 0.5:
            raise ConfigError(
                f"scale_fit_min_gain: must be a relative drop in [0, 0.5], got {self.scale_fit_min_gain!r}"
            )
        for name in ("height", "width"):
            v = getattr(self, name)
            if not isinstance(v, int) or (v != 0 and not 16 <= v <= 4096):
                raise ConfigError(f"{name}: must be 0 (default) or an integer in [16, 4096] px, got {v!r}")
        if not isinstance(self.window, int) or self.window < 1 or self.window % 2 == 0 or self.window > 31:
            raise ConfigError(f"window: must be an odd integer in [1, 31] px, got {self.window!r}")
        for name in ("compile", "test_time_flip"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if not isinstance(self.threads, int) or self.threads < 0:
            raise ConfigError(f"threads: must be an integer >= 0, got {self.threads!r}")
        if not isinstance(self.num_planes, int) or not 2 <= self.num_planes <= 256:
            raise ConfigError(f"num_planes: must be an integer in [2, 256], got {self.num_planes!r}")
        if not 0 < self.plane_min_depth_m < self.plane_max_depth_m:
            raise ConfigError(
                f"plane depth range: need 0 < plane_min_depth_m < plane_max_depth_m, "
                f"got {self.plane_min_depth_m}, {self.plane_max_depth_m}"
            )
        return self


def _check_real(obj: object, name: str, prefix: str = "") -> None:
    """Raise :class:`ConfigError` unless ``obj.name`` is a finite real number (not a bool)."""
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
        raise ConfigError(f"{prefix}{name}: must be a finite number, got {v!r}")


def parse_enum(cls: type[E], value: Any, name: str) -> E:
    """``cls(value)``, or a :class:`ConfigError` that names the field ``name``, the value and the choices."""
    try:
        return cls(value)
    except ValueError as err:
        choices = ", ".join(m.value for m in cls)
        raise ConfigError(f"{name}: expected one of {choices}, got {value!r}") from err


def from_dict(cls: type[T], data: dict[str, Any] | None, section: str = "", validate: bool = True) -> T:
    """Build dataclass ``cls`` from a dict; unknown keys raise :class:`ConfigError`.

    With ``validate`` the object's own ``validate()`` runs too (where it has one).
    """
    data = dict(data or {})
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    prefix = f"{section}." if section else ""
    if unknown:
        raise ConfigError(f"{prefix}{unknown[0]}: unknown key (known: {', '.join(sorted(names))})")
    obj = cls(**data)
    check = getattr(obj, "validate", None) if validate else None
    return check() if check else obj


PLANE_SPECS = ("auto", "inverse", "log", "adaptive", "paper")
"""Named plane sets of :attr:`EstimatorConfig.planes` (besides a planes YAML path)."""


def resolve_planes(spec: str, d_min: float, d_max: float, num_planes: int) -> np.ndarray:
    """Plane depths (m) from ``inverse``, ``log``, ``paper`` or a planes-YAML path."""
    if spec == "inverse":
        return inverse_depth_planes(d_min, d_max, num_planes)
    if spec == "log":
        return log_depth_planes(d_min, d_max, num_planes)
    if spec == "paper":
        return np.asarray(PAPER_HIST16_M, dtype=np.float64)
    if spec.endswith((".yaml", ".yml")):
        return load_planes(spec)
    raise ConfigError(f"planes: expected 'inverse', 'log', 'paper' or a .yaml path, got {spec!r}")
