"""Pose messages -> 4x4 camera-to-world matrices (metres), and back.

Accepted messages (either flavour, detected by their attributes):
``geometry_msgs/PoseStamped``, ``geometry_msgs/PoseWithCovarianceStamped``,
``nav_msgs/Odometry`` and ``geometry_msgs/TransformStamped``. Each gives
``world_T_child``: the pose of its child frame (the message's
``child_frame_id``, or the tracked frame) in ``header.frame_id``.

The camera pose is ``world_T_cam = world_T_child @ child_T_cam`` where
``child_T_cam`` is the optional static extrinsic, then (optionally) the fixed
rotation from a ROS body-convention frame (x forward, y left, z up, REP 103)
to the camera optical frame (x right, y down, z forward).
Quaternions are Hamilton, ``(x, y, z, w)`` as in ROS.
"""

from __future__ import annotations

import enum
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from maskmvs_ros.msgs.errors import BadInputReason, PoseAdapterError, QuaternionNormWarning
from maskmvs_ros.msgs.flavours import MessageTypes, copy_header

__all__ = [
    "PoseType",
    "BODY_T_OPTICAL",
    "QUATERNION_NORM_TOLERANCE",
    "detect_pose_type",
    "quaternion_to_matrix",
    "matrix_to_quaternion",
    "matrix_from_xyz_quat",
    "pose_to_matrix",
    "pose_stamped_from_matrix",
    "transform_stamped_from_matrix",
]

QUATERNION_NORM_TOLERANCE = 1e-3
"""A quaternion whose norm is further than this from 1 is normalised with a warning."""

BODY_T_OPTICAL = np.array(
    [
        [0.0, 0.0, 1.0, 0.0],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""Optical frame (x right, y down, z forward) in a ROS body frame (x forward, z up)."""


class PoseType(enum.Enum):
    """Which pose message layout to read."""

    POSE_STAMPED = "pose_stamped"
    POSE_WITH_COVARIANCE = "pose_with_covariance"
    ODOMETRY = "odometry"
    TRANSFORM = "transform"


# (path to the translation-bearing object, its xyz attribute, path to the quaternion)
_FIELDS = {
    PoseType.POSE_STAMPED: (("pose", "position"), ("pose", "orientation")),
    PoseType.POSE_WITH_COVARIANCE: (("pose", "pose", "position"), ("pose", "pose", "orientation")),
    PoseType.ODOMETRY: (("pose", "pose", "position"), ("pose", "pose", "orientation")),
    PoseType.TRANSFORM: (("transform", "translation"), ("transform", "rotation")),
}


def detect_pose_type(msg: Any) -> PoseType:
    """Guess the :class:`PoseType` of ``msg`` from its attributes."""
    if hasattr(msg, "transform"):
        return PoseType.TRANSFORM
    if hasattr(msg, "twist") and hasattr(msg, "child_frame_id"):
        return PoseType.ODOMETRY
    pose = getattr(msg, "pose", None)
    if pose is not None and hasattr(pose, "covariance"):
        return PoseType.POSE_WITH_COVARIANCE
    if pose is not None and hasattr(pose, "position"):
        return PoseType.POSE_STAMPED
    raise PoseAdapterError(
        f"message type={type(msg).__name__} is not a pose message; expected one of {[k.value for k in PoseType]}",
        BadInputReason.UNKNOWN_MESSAGE,
    )


def quaternion_to_matrix(q_xyzw: Sequence[float] | np.ndarray, field: str = "orientation") -> np.ndarray:
    """Rotation matrix (3, 3) of a Hamilton quaternion ``(x, y, z, w)``.

    Raises:
        PoseAdapterError(BAD_QUATERNION): non-finite or zero-norm quaternion.

    Warns:
        QuaternionNormWarning: norm off 1 by more than ``QUATERNION_NORM_TOLERANCE``
            (it is normalised; any small deviation is normalised silently).
    """
    q = np.asarray(q_xyzw, dtype=np.float64).reshape(4)
    if not np.all(np.isfinite(q)):
        raise PoseAdapterError(f"{field}={q.tolist()} (x, y, z, w) is not finite", BadInputReason.BAD_QUATERNION)
    norm = float(np.linalg.norm(q))
    if norm < 1e-12:
        raise PoseAdapterError(f"{field}={q.tolist()} (x, y, z, w) has zero norm", BadInputReason.BAD_QUATERNION)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        warnings.warn(f"{field}={q.tolist()} has norm {norm:.6f}; normalised", QuaternionNormWarning, stacklevel=3)
    x, y, z, w = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(R_33: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R_33, dtype=np.float64)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q_xyzw = np.asarray(q)
    q_xyzw /= np.linalg.norm(q_xyzw)
    return -q_xyzw if q_xyzw[3] < 0.0 else q_xyzw


def matrix_from_xyz_quat(
    xyz: Sequence[float] | np.ndarray,
    q_xyzw: Sequence[float] | np.ndarray,
    t_field: str = "position",
    q_field: str = "orientation",
) -> np.ndarray:
    """4x4 transform from a translation (m) and a quaternion ``(x, y, z, w)``.

    Raises:
        PoseAdapterError: non-finite translation (NONFINITE_POSE) or bad quaternion.
    """
    t = np.asarray(xyz, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(t)):
        raise PoseAdapterError(f"{t_field}={t.tolist()} is not finite", BadInputReason.NONFINITE_POSE)
    T_44 = np.eye(4)
    T_44[:3, :3] = quaternion_to_matrix(q_xyzw, field=q_field)
    T_44[:3, 3] = t
    return T_44


def _extrinsic_matrix(extrinsic: Any) -> np.ndarray:
    """``child_T_cam`` from a (4, 4) matrix or ``(x, y, z, qx, qy, qz, qw)``."""
    values = np.asarray(extrinsic, dtype=np.float64)
    if values.shape == (4, 4):
        if not np.all(np.isfinite(values)):
            raise PoseAdapterError(f"extrinsic={values.tolist()} is not finite", BadInputReason.NONFINITE_POSE)
        return values
    if values.shape == (7,):
        return matrix_from_xyz_quat(values[:3], values[3:], "extrinsic xyz", "extrinsic quaternion")
    raise PoseAdapterError(
        f"extrinsic shape={values.shape}; expected (4, 4) or 7 values x y z qx qy qz qw",
        BadInputReason.BAD_ARRAY,
    )


def pose_to_matrix(
    msg: Any,
    kind: PoseType | None = None,
    extrinsic: Any = None,
    body_to_optical: bool = False,
) -> np.ndarray:
    """Camera-to-world (4, 4) float64 matrix, metres, from a pose message.

    Args:
        msg: PoseStamped, PoseWithCovarianceStamped, Odometry or TransformStamped.
        kind: message layout; detected from the attributes when None.
        extrinsic: static ``child_T_cam`` (camera relative to the pose's child
            frame) as a (4, 4) matrix or ``(x, y, z, qx, qy, qz, qw)``.
        body_to_optical: the camera frame above uses the ROS body convention
            (x forward, z up); append :data:`BODY_T_OPTICAL`.

    Raises:
        PoseAdapterError: non-finite position (NONFINITE_POSE), zero-norm or
            non-finite quaternion (BAD_QUATERNION), not a pose message.
    """
    kind = detect_pose_type(msg) if kind is None else PoseType(kind)
    t_path, q_path = _FIELDS[kind]
    try:
        t_obj, q_obj = msg, msg
        for name in t_path:
            t_obj = getattr(t_obj, name)
        for name in q_path:
            q_obj = getattr(q_obj, name)
        xyz = (t_obj.x, t_obj.y, t_obj.z)
        q_xyzw = (q_obj.x, q_obj.y, q_obj.z, q_obj.w)
    except AttributeError as err:
        raise PoseAdapterError(
            f"message type={type(msg).__name__} lacks {'.'.join(t_path)} / {'.'.join(q_path)} for kind={kind.value}",
            BadInputReason.UNKNOWN_MESSAGE,
        ) from err
    world_T_cam = matrix_from_xyz_quat(xyz, q_xyzw, ".".join(t_path), ".".join(q_path))
    if extrinsic is not None:
        world_T_cam = world_T_cam @ _extrinsic_matrix(extrinsic)
    if body_to_optical:
        world_T_cam = world_T_cam @ BODY_T_OPTICAL
    return world_T_cam


def _checked_pose(world_T_cam: np.ndarray) -> np.ndarray:
    world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
    if world_T_cam.shape != (4, 4):
        raise PoseAdapterError(f"world_T_cam shape={world_T_cam.shape}; expected (4, 4)", BadInputReason.BAD_ARRAY)
    if not np.all(np.isfinite(world_T_cam)):
        raise PoseAdapterError(f"world_T_cam={world_T_cam.tolist()} is not finite", BadInputReason.NONFINITE_POSE)
    return world_T_cam


def pose_stamped_from_matrix(world_T_cam: np.ndarray, header: Any, types: MessageTypes) -> Any:
    """A PoseStamped of ``types`` for a (4, 4) camera-to-world matrix; ``header`` is copied."""
    world_T_cam = _checked_pose(world_T_cam)
    x, y, z = (float(v) for v in world_T_cam[:3, 3])
    qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(world_T_cam[:3, :3]))
    pose = types.Pose(
        position=types.Point(x=x, y=y, z=z),
        orientation=types.Quaternion(x=qx, y=qy, z=qz, w=qw),
    )
    return types.PoseStamped(header=copy_header(header, types), pose=pose)


def transform_stamped_from_matrix(
    world_T_cam: np.ndarray, header: Any, child_frame_id: str, types: MessageTypes
) -> Any:
    """A TransformStamped ``header.frame_id -> child_frame_id`` for a (4, 4) matrix."""
    world_T_cam = _checked_pose(world_T_cam)
    x, y, z = (float(v) for v in world_T_cam[:3, 3])
    qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(world_T_cam[:3, :3]))
    transform = types.Transform(
        translation=types.Vector3(x=x, y=y, z=z),
        rotation=types.Quaternion(x=qx, y=qy, z=qz, w=qw),
    )
    return types.TransformStamped(
        header=copy_header(header, types), child_frame_id=str(child_frame_id), transform=transform
    )
