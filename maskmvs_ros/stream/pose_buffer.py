"""Time-indexed camera-to-world poses, and the pose at an image stamp.

ROS-free: poses are float64 (4, 4) ``world_T_cam`` matrices in metres and
stamps are integer nanoseconds. :meth:`PoseBuffer.lookup` interpolates
between the two poses that bracket a stamp (linear translation, SLERP
rotation) when both lie within ``max_pose_dt_s`` of it, else takes the one
pose within ``max_pose_dt_s``, else refuses with a :class:`PoseRefusal`.

Tracking loss is a *barrier* in the timeline: a non-finite pose, or a pose
that moves faster than ``max_speed_m_s`` / ``max_speed_deg_s`` from its
stored neighbour, puts one there, and no lookup interpolates or reaches
across it.

Example:
    >>> buf = PoseBuffer(PoseBufferConfig(max_pose_dt_s=0.1))
    >>> buf.add(0, np.eye(4)); buf.add(100_000_000, np.eye(4))  # doctest: +SKIP
    >>> buf.lookup(50_000_000).method  # doctest: +SKIP
    <LookupMethod.INTERPOLATED: 'interpolated'>
"""

from __future__ import annotations

import bisect
import enum
import math
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np

from maskmvs_ros.errors import ConfigError, GeometryError

__all__ = [
    "PoseAddStatus",
    "LookupMethod",
    "PoseRefusal",
    "PoseBufferConfig",
    "PoseLookup",
    "PoseBuffer",
    "rotation_angle_deg",
    "interpolate_pose",
    "is_jump",
]

_NS_PER_S = 1e9
_POSE, _BARRIER = 1, 0  # sort order at equal stamps: a barrier precedes the pose


class PoseAddStatus(enum.Enum):
    """What :meth:`PoseBuffer.add` did with a pose."""

    STORED = "stored"
    OUT_OF_ORDER = "out_of_order"  # stored, older than the newest pose
    DUPLICATE = "duplicate"  # same stamp as a stored pose: replaced it
    NONFINITE = "nonfinite"  # not stored; tracking lost at this stamp
    JUMP = "jump"  # stored after a tracking-loss barrier


class LookupMethod(enum.Enum):
    """How a looked-up pose was obtained."""

    EXACT = "exact"
    INTERPOLATED = "interpolated"
    NEAREST = "nearest"


class PoseRefusal(enum.Enum):
    """Why no pose is given for a stamp."""

    EMPTY = "empty"  # no pose stored yet
    TOO_OLD = "too_old"  # before every stored pose by more than max_pose_dt_s
    TOO_NEW = "too_new"  # after every stored pose by more than max_pose_dt_s (wait for more)
    GAP = "gap"  # between two poses, each further than max_pose_dt_s
    TRACKING_LOST = "tracking_lost"  # next to a tracking-loss barrier


@dataclass(frozen=True)
class PoseBufferConfig:
    """Parameters of :class:`PoseBuffer`.

    Attributes:
        max_poses: poses (and barriers) kept; the oldest are dropped.
        max_pose_dt_s: largest time between an image stamp and a pose used for it, s.
        max_speed_m_s: faster translation between stored neighbours is a jump, m/s.
        max_speed_deg_s: faster rotation between stored neighbours is a jump, deg/s.
        min_speed_dt_s: floor on the time step of the speed test, s, so that
            noise between poses a few ms apart is not taken for a jump.
    """

    max_poses: int = 2000
    max_pose_dt_s: float = 0.05
    max_speed_m_s: float = 5.0
    max_speed_deg_s: float = 360.0
    min_speed_dt_s: float = 0.01

    def validate(self) -> PoseBufferConfig:
        """Raise ConfigError naming the first bad field; return self."""
        if int(self.max_poses) < 2:
            raise ConfigError(f"PoseBufferConfig.max_poses={self.max_poses} must be >= 2")
        for name in ("max_pose_dt_s", "max_speed_m_s", "max_speed_deg_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"PoseBufferConfig.{name}={value} must be finite and > 0")
        if not (math.isfinite(self.min_speed_dt_s) and self.min_speed_dt_s >= 0.0):
            raise ConfigError(f"PoseBufferConfig.min_speed_dt_s={self.min_speed_dt_s} must be finite and >= 0")
        return self


@dataclass(frozen=True)
class PoseLookup:
    """Result of :meth:`PoseBuffer.lookup`: a pose and how, or a refusal."""

    world_T_cam: np.ndarray | None
    method: LookupMethod | None
    refusal: PoseRefusal | None

    @property
    def ok(self) -> bool:
        """True when a pose was found."""
        return self.world_T_cam is not None


def rotation_angle_deg(a_R_b: np.ndarray) -> float:
    """Rotation angle of a (3, 3) rotation matrix, degrees in [0, 180]."""
    cos_angle = (float(np.trace(a_R_b)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_angle))))


def interpolate_pose(world_T_a: np.ndarray, world_T_b: np.ndarray, s: float) -> np.ndarray:
    """Pose at fraction ``s`` in [0, 1] from a to b: linear translation, SLERP rotation.

    SLERP is the geodesic ``R_a exp(s log(R_a^T R_b))``, via ``cv2.Rodrigues``.
    """
    R_a, R_b = world_T_a[:3, :3], world_T_b[:3, :3]
    rotvec_a_b, _ = cv2.Rodrigues(np.ascontiguousarray(R_a.T @ R_b))
    R_step, _ = cv2.Rodrigues(rotvec_a_b * s)
    world_T_s = np.eye(4)
    world_T_s[:3, :3] = R_a @ R_step
    world_T_s[:3, 3] = (1.0 - s) * world_T_a[:3, 3] + s * world_T_b[:3, 3]
    return world_T_s


def is_jump(
    world_T_a: np.ndarray,
    world_T_b: np.ndarray,
    dt_s: float,
    max_speed_m_s: float,
    max_speed_deg_s: float,
    min_dt_s: float = 0.0,
) -> bool:
    """True when going from pose a to pose b in ``dt_s`` seconds exceeds either speed limit.

    The time step is floored at ``min_dt_s``.
    """
    dt_s = max(abs(dt_s), min_dt_s, 1e-9)
    distance_m = float(np.linalg.norm(world_T_b[:3, 3] - world_T_a[:3, 3]))
    angle_deg = rotation_angle_deg(world_T_a[:3, :3].T @ world_T_b[:3, :3])
    return distance_m / dt_s > max_speed_m_s or angle_deg / dt_s > max_speed_deg_s


class PoseBuffer:
    """Bounded, time-sorted store of ``world_T_cam`` poses with tracking-loss barriers."""

    def __init__(self, config: PoseBufferConfig | None = None) -> None:
        self.config = (config or PoseBufferConfig()).validate()
        self._max_dt_ns = int(round(self.config.max_pose_dt_s * _NS_PER_S))
        self._keys: list[tuple[int, int]] = []  # (stamp_ns, _POSE or _BARRIER), sorted
        self._poses: list[np.ndarray | None] = []  # None for a barrier
        self._n_poses = 0
        self.tracking_losses = 0
        """Number of non-finite poses and jumps seen."""

    def __len__(self) -> int:
        """Number of stored poses (barriers not counted)."""
        return self._n_poses

    def clear(self) -> None:
        """Forget every pose and barrier (the loss counter is kept)."""
        self._keys.clear()
        self._poses.clear()
        self._n_poses = 0

    def _insert(self, key: tuple[int, int], pose: np.ndarray | None) -> None:
        index = bisect.bisect_left(self._keys, key)
        if index < len(self._keys) and self._keys[index] == key:
            return
        self._keys.insert(index, key)
        self._poses.insert(index, pose)
        self._n_poses += pose is not None
        while len(self._keys) > self.config.max_poses:
            self._keys.pop(0)
            self._n_poses -= self._poses.pop(0) is not None

    def _jumps(self, stamp_ns: int, world_T_cam: np.ndarray, index: int) -> bool:
        cfg = self.config
        neighbour = self._poses[index] if 0 <= index < len(self._keys) else None
        if neighbour is not None:
            dt_s = (stamp_ns - self._keys[index][0]) / _NS_PER_S
            return is_jump(neighbour, world_T_cam, dt_s, cfg.max_speed_m_s, cfg.max_speed_deg_s, cfg.min_speed_dt_s)
        return False

    def add(self, stamp_ns: int, world_T_cam: np.ndarray) -> PoseAddStatus:
        """Store one camera-to-world pose (metres) at ``stamp_ns`` (int ns).

        A non-finite pose is not stored: it leaves a barrier at its stamp. A
        pose that jumps from its earlier (or later) stored neighbour is stored
        behind (or before) a barrier. Both count in ``tracking_losses``.

        Raises:
            GeometryError: ``world_T_cam`` is not (4, 4).
        """
        stamp_ns = int(stamp_ns)
        world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
        if world_T_cam.shape != (4, 4):
            raise GeometryError(f"world_T_cam shape={world_T_cam.shape}; expected (4, 4)")
        if not np.all(np.isfinite(world_T_cam)):
            self.tracking_losses += 1
            self._insert((stamp_ns, _BARRIER), None)
            return PoseAddStatus.NONFINITE
        key = (stamp_ns, _POSE)
        index = bisect.bisect_left(self._keys, key)
        if index < len(self._keys) and self._keys[index] == key:
            self._poses[index] = world_T_cam.copy()
            return PoseAddStatus.DUPLICATE
        is_last = index == len(self._keys)
        jump_before = self._jumps(stamp_ns, world_T_cam, index - 1)
        jump_after = self._jumps(stamp_ns, world_T_cam, index)
        if jump_after:
            self._insert((self._keys[index][0], _BARRIER), None)
        if jump_before:
            self._insert((stamp_ns, _BARRIER), None)
        self._insert(key, world_T_cam.copy())
        if jump_before or jump_after:
            self.tracking_losses += 1
            return PoseAddStatus.JUMP
        return PoseAddStatus.STORED if is_last else PoseAddStatus.OUT_OF_ORDER

    def lookup(self, stamp_ns: int) -> PoseLookup:
        """Camera-to-world pose at ``stamp_ns`` (int ns), or the reason there is none."""
        if self._n_poses == 0:
            return PoseLookup(None, None, PoseRefusal.EMPTY)
        stamp_ns = int(stamp_ns)
        index = bisect.bisect_left(self._keys, (stamp_ns, _POSE))
        n = len(self._keys)
        if index < n and self._keys[index] == (stamp_ns, _POSE):
            return PoseLookup(cast(np.ndarray, self._poses[index]).copy(), LookupMethod.EXACT, None)
        left = index - 1 if index > 0 else None
        right = index if index < n else None
        left_pose = self._poses[left] if left is not None else None
        right_pose = self._poses[right] if right is not None else None
        dt_left = stamp_ns - self._keys[left][0] if left is not None else None
        dt_right = self._keys[right][0] - stamp_ns if right is not None else None
        if left is not None and left_pose is None and dt_left == 0:
            return PoseLookup(None, None, PoseRefusal.TRACKING_LOST)  # lost exactly at this stamp
        left_ok = left_pose is not None and dt_left is not None and dt_left <= self._max_dt_ns
        right_ok = right_pose is not None and dt_right is not None and dt_right <= self._max_dt_ns
        if left_ok and right_ok:
            s = cast(int, dt_left) / (cast(int, dt_left) + cast(int, dt_right))
            interpolated = interpolate_pose(cast(np.ndarray, left_pose), cast(np.ndarray, right_pose), s)
            return PoseLookup(interpolated, LookupMethod.INTERPOLATED, None)
        if left_ok or right_ok:
            nearest = cast(np.ndarray, left_pose if left_ok else right_pose)
            return PoseLookup(nearest.copy(), LookupMethod.NEAREST, None)
        if (left is not None and left_pose is None) or (right is not None and right_pose is None):
            return PoseLookup(None, None, PoseRefusal.TRACKING_LOST)
        if right is None:
            return PoseLookup(None, None, PoseRefusal.TOO_NEW)
        if left is None:
            return PoseLookup(None, None, PoseRefusal.TOO_OLD)
        return PoseLookup(None, None, PoseRefusal.GAP)

    @property
    def newest_stamp_ns(self) -> int | None:
        """Stamp of the newest stored pose, or None."""
        for key, pose in zip(reversed(self._keys), reversed(self._poses)):
            if pose is not None:
                return key[0]
        return None
