"""A ROS-free TF buffer, shared by replay (``--pose-from-tf``) and the node (``pose_source: tf``).

It stores the transforms of ``tf2_msgs/msg/TFMessage`` messages from ``/tf``
(dynamic, time-stamped) and ``/tf_static`` (valid at every time), as a tree
in which each child frame has one parent, like tf2. A transform
``header.frame_id -> child_frame_id`` is ``parent_T_child``: the child
frame's pose in the parent (metres).

:meth:`TfBuffer.lookup` chains the edges between two frames through their
nearest common ancestor: ``target_T_source = inv(anc_T_target) @ anc_T_source``.
Each dynamic edge is looked up at the requested stamp in its own
:class:`~maskmvs_ros.stream.pose_buffer.PoseBuffer` (interpolation between the two
samples that bracket the stamp, linear translation and SLERP rotation with
:func:`~maskmvs_ros.stream.pose_buffer.interpolate_pose`, when both lie within
``max_dt_s``; else the one sample within ``max_dt_s``; else a refusal), so TF
poses are associated exactly as pose messages are. Frame ids are compared
without a leading ``/`` (tf2 does the same).

Example::

    tf = TfBuffer(max_dt_s=0.05)
    tf.add_message(tf_msg)                   # from /tf
    tf.add_message(static_msg, static=True)  # from /tf_static
    found = tf.lookup("world", "camera_optical_frame", stamp_ns)
    world_T_cam = found.target_T_source if found.ok else None
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from maskmvs_ros.msgs.errors import AdapterError
from maskmvs_ros.msgs.flavours import stamp_ns
from maskmvs_ros.msgs.pose import PoseType, pose_to_matrix
from maskmvs_ros.stream.pose_buffer import PoseBuffer, PoseBufferConfig, PoseRefusal

__all__ = ["TfRefusal", "TfLookup", "TfBuffer", "TF_MSGTYPE"]

TF_MSGTYPE = "tf2_msgs/msg/TFMessage"
_MAX_DEPTH = 64  # deepest frame tree walked (guards against a cycle)
_NO_SPEED_LIMIT = 1e12  # TF edges are not checked for tracking jumps here (the pipeline does it)


class TfRefusal(enum.Enum):
    """Why a TF chain lookup found no transform (edge-level refusals are PoseRefusal)."""

    UNKNOWN_FRAME = "unknown_frame"  # a frame was never seen in any transform
    NOT_CONNECTED = "not_connected"  # the frames are in different trees
    CYCLE = "cycle"  # the parent links loop


@dataclass(frozen=True)
class TfLookup:
    """Result of :meth:`TfBuffer.lookup`: ``target_T_source`` (4, 4, m) or a refusal."""

    target_T_source: np.ndarray | None
    refusal: TfRefusal | PoseRefusal | None = None

    @property
    def ok(self) -> bool:
        """True when a transform was found."""
        return self.target_T_source is not None


class _Edge:
    """``parent_T_child``: one static matrix, or a time series of samples."""

    def __init__(self, parent: str, static: bool, max_dt_s: float, max_samples: int) -> None:
        self.parent = parent
        self.static = static
        self.matrix: np.ndarray | None = None
        self.samples: PoseBuffer | None = None
        if not static:
            self.samples = PoseBuffer(
                PoseBufferConfig(
                    max_poses=max_samples,
                    max_pose_dt_s=max_dt_s,
                    max_speed_m_s=_NO_SPEED_LIMIT,
                    max_speed_deg_s=_NO_SPEED_LIMIT,
                )
            )

    def at(self, stamp: int) -> np.ndarray | PoseRefusal:
        if self.samples is None:  # static
            return cast(np.ndarray, self.matrix)
        found = self.samples.lookup(stamp)
        return cast(np.ndarray, found.world_T_cam) if found.ok else cast(PoseRefusal, found.refusal)

    def covers(self, stamp: int) -> bool:
        """True when no later sample can change the value at ``stamp``."""
        if self.samples is None:  # static
            return True
        newest = self.samples.newest_stamp_ns
        return newest is not None and newest >= stamp


def _frame(frame_id: str) -> str:
    return str(frame_id).lstrip("/")


class TfBuffer:
    """TF tree of static and time-stamped transforms (see the module docstring).

    Args:
        max_dt_s: largest time from a lookup stamp to a dynamic sample used, s.
        max_samples: samples kept per dynamic edge (oldest dropped).

    Attributes:
        errors: number of transforms refused (non-finite, bad quaternion, no frame id).
    """

    def __init__(self, max_dt_s: float = 0.05, max_samples: int = 4000) -> None:
        self.max_dt_s = float(max_dt_s)
        self.max_samples = int(max_samples)
        self._edges: dict[str, _Edge] = {}
        self.errors = 0

    @property
    def frames(self) -> set[str]:
        """Every frame id seen (parents and children)."""
        return set(self._edges) | {e.parent for e in self._edges.values()}

    def add_transform(
        self, parent: str, child: str, stamp_ns_: int, parent_T_child: np.ndarray, static: bool = False
    ) -> None:
        """Store ``parent_T_child`` (4, 4, m) at ``stamp_ns_`` (ignored when ``static``).

        A child that gets a new parent, or switches between static and
        dynamic, forgets its old samples (one parent per frame, as in tf2).
        """
        parent, child = _frame(parent), _frame(child)
        edge = self._edges.get(child)
        if edge is None or edge.parent != parent or edge.static != static:
            edge = _Edge(parent, static, self.max_dt_s, self.max_samples)
            self._edges[child] = edge
        matrix = np.asarray(parent_T_child, dtype=np.float64)
        if edge.samples is None:  # static
            edge.matrix = matrix.copy()
        else:
            edge.samples.add(int(stamp_ns_), matrix)

    def add_message(self, msg: Any, static: bool = False) -> int:
        """Store every transform of a TFMessage; returns how many were stored."""
        stored = 0
        for transform in msg.transforms:
            parent, child = _frame(transform.header.frame_id), _frame(transform.child_frame_id)
            try:
                if not parent or not child or parent == child:
                    raise ValueError(f"transform {parent!r} -> {child!r}")
                matrix = pose_to_matrix(transform, PoseType.TRANSFORM)
            except (AdapterError, ValueError):
                self.errors += 1
                continue
            self.add_transform(parent, child, stamp_ns(transform.header), matrix, static)
            stored += 1
        return stored

    def clear_dynamic(self) -> None:
        """Forget every time-stamped transform (a clock reset); static ones stay."""
        self._edges = {child: edge for child, edge in self._edges.items() if edge.static}

    def _path_to_root(self, frame: str) -> list[str] | TfRefusal:
        path = [frame]
        while path[-1] in self._edges:
            path.append(self._edges[path[-1]].parent)
            if len(path) > _MAX_DEPTH or path[-1] in path[:-1]:
                return TfRefusal.CYCLE
        return path

    def chain(self, target: str, source: str) -> tuple[list[str], list[str]] | TfRefusal:
        """Frames from ``target`` and from ``source`` up to their common ancestor (inclusive)."""
        target, source = _frame(target), _frame(source)
        known = self.frames
        if target not in known or source not in known:
            return TfRefusal.UNKNOWN_FRAME
        up_t, up_s = self._path_to_root(target), self._path_to_root(source)
        if isinstance(up_t, TfRefusal):
            return up_t
        if isinstance(up_s, TfRefusal):
            return up_s
        on_t = set(up_t)
        for k, frame in enumerate(up_s):
            if frame in on_t:
                return up_t[: up_t.index(frame) + 1], up_s[: k + 1]
        return TfRefusal.NOT_CONNECTED

    def _anc_T(self, path: list[str], stamp: int) -> np.ndarray | PoseRefusal:
        """``anc_T_frame`` for ``path = [frame, parent, ..., anc]``."""
        anc_T_frame = np.eye(4)
        for child in path[:-1]:
            parent_T_child = self._edges[child].at(stamp)
            if isinstance(parent_T_child, PoseRefusal):
                return parent_T_child
            anc_T_frame = parent_T_child @ anc_T_frame
        return anc_T_frame

    def lookup(self, target: str, source: str, stamp_ns_: int) -> TfLookup:
        """``target_T_source`` at ``stamp_ns_``: the pose of ``source`` in ``target`` (m)."""
        found = self.chain(target, source)
        if isinstance(found, TfRefusal):
            return TfLookup(None, found)
        up_t, up_s = found
        anc_T_target = self._anc_T(up_t, int(stamp_ns_))
        if isinstance(anc_T_target, PoseRefusal):
            return TfLookup(None, anc_T_target)
        anc_T_source = self._anc_T(up_s, int(stamp_ns_))
        if isinstance(anc_T_source, PoseRefusal):
            return TfLookup(None, anc_T_source)
        return TfLookup(np.linalg.inv(anc_T_target) @ anc_T_source)

    def ready(self, target: str, source: str, stamp_ns_: int) -> bool:
        """True when the chain exists and every dynamic edge has a sample at or after ``stamp_ns_``.

        Then no transform still to come can change :meth:`lookup` at that stamp.
        """
        found = self.chain(target, source)
        if isinstance(found, TfRefusal):
            return False
        return all(self._edges[child].covers(int(stamp_ns_)) for path in found for child in path[:-1])
