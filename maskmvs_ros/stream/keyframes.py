"""Keyframe buffer and neighbour selection by baseline (after DeepVideoMVS).

ROS-free. Poses are float64 (4, 4) camera-to-world matrices in metres,
stamps integer nanoseconds.

Pose distance (DeepVideoMVS), on the relative pose ``a_T_b = inv(world_T_a) @ world_T_b``
with rotation R and translation t (m)::

    d = sqrt(|t|^2 + 2 (1 - trace(R) / 3))

(``trace(R)`` clamped to 3; for a rotation by angle theta the second term is
``4/3 (1 - cos theta)``). A frame becomes a keyframe when d from the last
keyframe exceeds ``keyframe_min_distance``.

Neighbour penalty for a candidate at baseline b = |t| (m) from the reference::

    p = w_b (b - optimal_baseline)^2 + (|R - I|_F / sqrt(8))^2 + overlap_weight * r^2

with ``w_b = short_baseline_weight`` below the optimum and 1 above, and r the
distance of the projected reference centre point from the candidate image
centre, normalised to 1 at the image border. Candidates older than
``max_age_s``, with b outside [min_baseline, max_baseline], rotated more than
``max_rotation_deg``, or that do not see the reference centre ray at
``median_depth_m`` are rejected. The lowest penalties win.

With ``baseline_depth_m`` > 0 the baseline limits and ``keyframe_min_distance`` are
given for a scene whose median depth is ``baseline_depth_m`` and scale with the
median depth of the last estimate (parallax, not metres, is what the sweep needs):
one setting serves a bin at 0.4 m and a room at 3 m.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from maskmvs_ros.errors import ConfigError, GeometryError
from maskmvs_ros.stream.pose_buffer import is_jump, rotation_angle_deg
from maskmvs_ros.types import PosedImage

__all__ = [
    "KeyframeConfig",
    "NoNeighbourReason",
    "ResetReason",
    "AddStatus",
    "AddResult",
    "Selection",
    "KeyframeBuffer",
    "pose_distance",
    "select_neighbours",
]

_NS_PER_S = 1e9
_MIN_BASELINE_SCALE, _MAX_BASELINE_SCALE = 0.05, 20.0


@dataclass(frozen=True)
class KeyframeConfig:
    """Keyframe and neighbour-selection parameters (metres, degrees, seconds)."""

    max_keyframes: int = 30
    keyframe_min_distance: float = 0.1  # pose-distance units (m, and rotation term)
    optimal_baseline: float = 0.15  # m
    min_baseline: float = 0.05  # m
    max_baseline: float = 0.5  # m
    max_rotation_deg: float = 30.0
    max_age_s: float = 20.0
    max_gap_s: float = 1.0  # longer pause between frames resets the buffer
    max_speed_m_s: float = 5.0  # faster between consecutive frames is a jump
    max_speed_deg_s: float = 360.0
    min_speed_dt_s: float = 0.01
    default_median_depth_m: float = 2.0
    short_baseline_weight: float = 5.0
    overlap_weight: float = 0.01
    baseline_depth_m: float = 0.0  # > 0: the distances above hold at this median depth and scale with it

    def at_depth(self, median_depth_m: float | None) -> KeyframeConfig:
        """These limits for a scene of median depth ``median_depth_m`` (m).

        Unchanged when ``baseline_depth_m`` is 0 or the depth is unknown;
        otherwise the baselines and ``keyframe_min_distance`` are multiplied by
        ``median_depth_m / baseline_depth_m``, clamped to [0.05, 20].
        """
        if not self.baseline_depth_m > 0 or median_depth_m is None or not median_depth_m > 0:
            return self
        return self.scaled(min(max(median_depth_m / self.baseline_depth_m, _MIN_BASELINE_SCALE), _MAX_BASELINE_SCALE))

    def scaled(self, factor: float) -> KeyframeConfig:
        """These limits with the baselines and ``keyframe_min_distance`` multiplied by ``factor`` (unitless).

        ``baseline_depth_m`` is kept.
        """
        return dataclasses.replace(
            self,
            keyframe_min_distance=self.keyframe_min_distance * factor,
            optimal_baseline=self.optimal_baseline * factor,
            min_baseline=self.min_baseline * factor,
            max_baseline=self.max_baseline * factor,
        )

    def validate(self) -> KeyframeConfig:
        """Raise ConfigError naming the first bad field and value; return self."""
        if int(self.max_keyframes) < 1 or int(self.max_keyframes) != self.max_keyframes:
            raise ConfigError(f"KeyframeConfig.max_keyframes={self.max_keyframes} must be an integer >= 1")
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"KeyframeConfig.{f.name}={value} must be finite and >= 0")
        for name in (
            "max_rotation_deg",
            "max_age_s",
            "max_gap_s",
            "max_speed_m_s",
            "max_speed_deg_s",
            "default_median_depth_m",
            "max_baseline",
        ):
            if getattr(self, name) <= 0:
                raise ConfigError(f"KeyframeConfig.{name}={getattr(self, name)} must be > 0")
        if self.min_baseline >= self.max_baseline:
            raise ConfigError(
                f"KeyframeConfig.min_baseline={self.min_baseline} must be < max_baseline={self.max_baseline}"
            )
        if not self.min_baseline <= self.optimal_baseline <= self.max_baseline:
            raise ConfigError(
                f"KeyframeConfig.optimal_baseline={self.optimal_baseline} must lie in "
                f"[min_baseline={self.min_baseline}, max_baseline={self.max_baseline}]"
            )
        return self


class NoNeighbourReason(enum.Enum):
    """Why no keyframe qualified as a neighbour (the most frequent rejection)."""

    EMPTY = "empty"
    TOO_CLOSE = "too_close"  # baseline < min_baseline, e.g. pure rotation
    TOO_FAR = "too_far"
    ROTATION = "rotation"
    TOO_OLD = "too_old"
    NO_OVERLAP = "no_overlap"


class ResetReason(enum.Enum):
    """Why the keyframe buffer was emptied."""

    NONFINITE_POSE = "nonfinite_pose"
    GAP = "gap"
    JUMP = "jump"
    MANUAL = "manual"


class AddStatus(enum.Enum):
    """What :meth:`KeyframeBuffer.add` did with a frame."""

    KEYFRAME = "keyframe"
    NOT_KEYFRAME = "not_keyframe"  # too close to the last keyframe
    REJECTED_NONFINITE = "rejected_nonfinite"
    REJECTED_OUT_OF_ORDER = "rejected_out_of_order"  # stamp not after the previous frame


@dataclass(frozen=True)
class AddResult:
    """Outcome of :meth:`KeyframeBuffer.add`.

    Attributes:
        status: what happened to the frame.
        reset: the buffer was emptied just before (None if not).
        distance: pose distance to the last keyframe, None if there was none.
    """

    status: AddStatus
    reset: ResetReason | None = None
    distance: float | None = None

    @property
    def is_keyframe(self) -> bool:
        """True when the frame became a keyframe."""
        return self.status is AddStatus.KEYFRAME


@dataclass(frozen=True)
class Selection:
    """Chosen neighbours, best (lowest penalty) first.

    Attributes:
        neighbours: the chosen candidates (PosedImage from a KeyframeBuffer).
        indices: their indices in the candidate list.
        penalties: their penalties.
        reason: why none qualified (None when at least one did).
        rejected: number of candidates rejected, per reason.
    """

    neighbours: list[Any]
    indices: list[int]
    penalties: list[float]
    reason: NoNeighbourReason | None
    rejected: dict[NoNeighbourReason, int] = field(default_factory=dict)


def _relative(world_T_a: np.ndarray, world_T_b: np.ndarray | None) -> np.ndarray:
    if world_T_b is None:
        return np.asarray(world_T_a, dtype=np.float64)
    return np.linalg.inv(world_T_a) @ world_T_b


def pose_distance(world_T_a: np.ndarray, world_T_b: np.ndarray | None = None) -> float:
    """DeepVideoMVS pose distance ``sqrt(|t|^2 + 2 (1 - trace(R)/3))`` of ``a_T_b``.

    Args:
        world_T_a: (4, 4) camera-to-world of a, or the relative pose a_T_b
            itself when ``world_T_b`` is None.
        world_T_b: (4, 4) camera-to-world of b.
    """
    a_T_b = _relative(world_T_a, world_T_b)
    trace = min(3.0, float(np.trace(a_T_b[:3, :3])))
    return math.sqrt(float(a_T_b[:3, 3] @ a_T_b[:3, 3]) + 2.0 * (1.0 - trace / 3.0))


def _centre_overlap(
    world_T_ref: np.ndarray, world_T_cand: np.ndarray, depth_m: float, K_33: np.ndarray, size_hw: tuple[int, int]
) -> float | None:
    """Normalised image radius where the reference centre point lands in the candidate, None if unseen."""
    point_w = world_T_ref[:3, :3] @ np.array([0.0, 0.0, depth_m]) + world_T_ref[:3, 3]
    cand_R_w = world_T_cand[:3, :3].T
    point_c = cand_R_w @ (point_w - world_T_cand[:3, 3])
    if point_c[2] <= 1e-6:
        return None
    u, v, _ = K_33 @ (point_c / point_c[2])
    height, width = size_hw
    if not (-0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
        return None
    du = (u - (width - 1) / 2.0) / (width / 2.0)
    dv = (v - (height - 1) / 2.0) / (height / 2.0)
    return max(abs(du), abs(dv))


def select_neighbours(
    world_T_ref: np.ndarray,
    stamp_ns: int,
    candidates: Sequence[Any],
    n: int,
    median_depth_m: float | None = None,
    K_33: np.ndarray | None = None,
    image_size_hw: tuple[int, int] | None = None,
    config: KeyframeConfig | None = None,
) -> Selection:
    """Pick up to ``n`` candidates with the lowest penalty (see the module docstring).

    Args:
        world_T_ref: (4, 4) camera-to-world of the reference frame, metres.
        stamp_ns: reference stamp, int ns; candidates at the same stamp are skipped.
        candidates: objects with ``world_T_cam`` and ``stamp_ns`` (PosedImage,
            SequenceFrame), and ``K_33``/``image_hw3`` if those are not given.
        n: number of neighbours wanted (>= 1).
        median_depth_m: depth of the overlap test point on the reference
            optical axis, m; ``config.default_median_depth_m`` when None.
        K_33: candidate camera intrinsics (px) for the overlap test; when None each candidate's own ``K_33``.
        image_size_hw: candidate image size (px) for the overlap test; when None each candidate's
            ``image_hw3.shape[:2]``.
        config: the thresholds (default :class:`KeyframeConfig`).

    Raises:
        GeometryError: non-finite reference pose, or n < 1.
    """
    cfg = config or KeyframeConfig()
    world_T_ref = np.asarray(world_T_ref, dtype=np.float64)
    if world_T_ref.shape != (4, 4) or not np.all(np.isfinite(world_T_ref)):
        raise GeometryError(f"world_T_ref={world_T_ref.tolist()} must be a finite (4, 4) matrix")
    if n < 1:
        raise GeometryError(f"n={n} neighbours requested; must be >= 1")
    depth_m = cfg.default_median_depth_m if median_depth_m is None or not median_depth_m > 0 else median_depth_m
    cfg = cfg.at_depth(median_depth_m)
    ref_T_world = np.linalg.inv(world_T_ref)
    rejected: dict[NoNeighbourReason, int] = collections.Counter()
    scored: list[tuple[float, int]] = []
    for index, cand in enumerate(candidates):
        if int(cand.stamp_ns) == int(stamp_ns):
            continue
        world_T_cand = np.asarray(cand.world_T_cam, dtype=np.float64)
        ref_T_cand = ref_T_world @ world_T_cand
        baseline_m = float(np.linalg.norm(ref_T_cand[:3, 3]))
        reason = None
        if abs(int(stamp_ns) - int(cand.stamp_ns)) / _NS_PER_S > cfg.max_age_s:
            reason = NoNeighbourReason.TOO_OLD
        elif baseline_m < cfg.min_baseline:
            reason = NoNeighbourReason.TOO_CLOSE
        elif baseline_m > cfg.max_baseline:
            reason = NoNeighbourReason.TOO_FAR
        elif rotation_angle_deg(ref_T_cand[:3, :3]) > cfg.max_rotation_deg:
            reason = NoNeighbourReason.ROTATION
        else:
            cand_K_33 = np.asarray(cand.K_33 if K_33 is None else K_33, dtype=np.float64)
            h, w = cand.image_hw3.shape[:2] if image_size_hw is None else image_size_hw
            size_hw = (int(h), int(w))
            radius = _centre_overlap(world_T_ref, world_T_cand, depth_m, cand_K_33, size_hw)
            if radius is None:
                reason = NoNeighbourReason.NO_OVERLAP
        if reason is not None:
            rejected[reason] += 1
            continue
        assert radius is not None  # set with reason None
        t_diff = baseline_m - cfg.optimal_baseline
        t_penalty = (cfg.short_baseline_weight if t_diff < 0 else 1.0) * t_diff**2
        r_score = float(np.linalg.norm(ref_T_cand[:3, :3] - np.eye(3))) / math.sqrt(8.0)
        scored.append((t_penalty + r_score**2 + cfg.overlap_weight * radius**2, index))
    scored.sort()
    chosen = scored[:n]
    reason = None
    if not chosen:
        # the most frequent rejection; ties go to the first in enum order
        order = list(NoNeighbourReason)
        reason = max(rejected, key=lambda r: (rejected[r], -order.index(r))) if rejected else NoNeighbourReason.EMPTY
    return Selection(
        neighbours=[candidates[i] for _, i in chosen],
        indices=[i for _, i in chosen],
        penalties=[p for p, _ in chosen],
        reason=reason,
        rejected=dict(rejected),
    )


class KeyframeBuffer:
    """Bounded buffer of keyframes (PosedImage, already at network resolution).

    Example:
        >>> buf = KeyframeBuffer(KeyframeConfig())  # doctest: +SKIP
        >>> buf.add(frame).is_keyframe  # doctest: +SKIP
        >>> sel = buf.select(frame.world_T_cam, frame.stamp_ns, n=2, median_depth_m=1.5)  # doctest: +SKIP
    """

    def __init__(self, config: KeyframeConfig | None = None) -> None:
        self.config = (config or KeyframeConfig()).validate()
        self._keyframes: collections.deque[PosedImage] = collections.deque(maxlen=int(self.config.max_keyframes))
        self._last: PosedImage | None = None  # last accepted frame, keyframe or not
        self._median_depth_m: float | None = None  # of the last select(): scales keyframe_min_distance
        self.resets = 0
        """Number of times tracking loss (or :meth:`reset`) emptied a non-empty buffer."""

    def __len__(self) -> int:
        return len(self._keyframes)

    @property
    def keyframes(self) -> list[PosedImage]:
        """The keyframes, oldest first (a copy of the list)."""
        return list(self._keyframes)

    def reset(self, reason: ResetReason = ResetReason.MANUAL) -> bool:
        """Drop every keyframe; count it if there was anything to drop. Returns that."""
        had_state = bool(self._keyframes) or self._last is not None
        self._keyframes.clear()
        self._last = None
        self.resets += had_state
        return had_state

    def add(self, frame: PosedImage) -> AddResult:
        """Offer one frame; it is kept if it is far enough from the last keyframe.

        Tracking loss empties the buffer first: a non-finite pose (the frame is
        dropped), more than ``max_gap_s`` since the previous frame, or a jump
        faster than ``max_speed_m_s`` / ``max_speed_deg_s``.
        """
        cfg = self.config
        world_T_cam = np.asarray(frame.world_T_cam, dtype=np.float64)
        if world_T_cam.shape != (4, 4):
            raise GeometryError(f"frame.world_T_cam shape={world_T_cam.shape}; expected (4, 4)")
        if not np.all(np.isfinite(world_T_cam)):
            had_state = self.reset(ResetReason.NONFINITE_POSE)
            return AddResult(AddStatus.REJECTED_NONFINITE, ResetReason.NONFINITE_POSE if had_state else None)
        reset = None
        last = self._last
        if last is not None:
            dt_s = (int(frame.stamp_ns) - int(last.stamp_ns)) / _NS_PER_S
            if dt_s <= 0:
                return AddResult(AddStatus.REJECTED_OUT_OF_ORDER)
            if dt_s > cfg.max_gap_s:
                reset = ResetReason.GAP
            elif is_jump(
                last.world_T_cam, world_T_cam, dt_s, cfg.max_speed_m_s, cfg.max_speed_deg_s, cfg.min_speed_dt_s
            ):
                reset = ResetReason.JUMP
            if reset is not None:
                self.reset(reset)
        self._last = frame
        if not self._keyframes:
            self._keyframes.append(frame)
            return AddResult(AddStatus.KEYFRAME, reset, None)
        distance = pose_distance(self._keyframes[-1].world_T_cam, world_T_cam)
        if distance > cfg.at_depth(self._median_depth_m).keyframe_min_distance:
            self._keyframes.append(frame)
            return AddResult(AddStatus.KEYFRAME, reset, distance)
        return AddResult(AddStatus.NOT_KEYFRAME, reset, distance)

    def select(
        self,
        world_T_ref: np.ndarray,
        stamp_ns: int,
        n: int,
        median_depth_m: float | None = None,
        K_33: np.ndarray | None = None,
        image_size_hw: tuple[int, int] | None = None,
    ) -> Selection:
        """Up to ``n`` keyframes to use as neighbours of a reference (see :func:`select_neighbours`)."""
        self._median_depth_m = median_depth_m
        return select_neighbours(
            world_T_ref, stamp_ns, list(self._keyframes), n, median_depth_m, K_33, image_size_hw, self.config
        )
