"""Rigid poses and intrinsics helpers (numpy, float64).

Poses are 4x4 homogeneous matrices named ``a_T_b``: they map points from
frame ``b`` to frame ``a``. Camera poses are ``world_T_cam`` (camera optical
frame: x right, y down, z forward; metres). Intrinsics ``K_33`` are pixels.
"""

from __future__ import annotations

import numpy as np

from maskmvs_ros.errors import GeometryError

__all__ = [
    "MIRROR_X_44",
    "check_pose",
    "check_intrinsics",
    "invert_pose",
    "mirror_intrinsics",
    "relative_pose",
    "scale_intrinsics",
]

MIRROR_X_44 = np.diag([-1.0, 1.0, 1.0, 1.0])
"""Mirrors x. A left-right image flip of every view of a set of views is the same scene seen through
cameras posed at ``world_T_cam @ MIRROR_X_44`` (improper poses: training's ``_flip_tuple``) or, the same
relative poses, at ``MIRROR_X_44 @ world_T_cam @ MIRROR_X_44`` (proper poses in the mirrored world:
:func:`maskmvs_ros.core.estimator.mirror_view`)."""


def check_pose(a_T_b: np.ndarray, name: str = "pose") -> np.ndarray:
    """Return ``a_T_b`` as float64 (4, 4) or raise :class:`GeometryError`.

    A pose must be finite, have a bottom row (0, 0, 0, 1) and a rotation block
    that is orthonormal with determinant +1 (tolerance 1e-3).
    """
    T = np.asarray(a_T_b, dtype=np.float64)
    if T.shape != (4, 4):
        raise GeometryError(f"{name}: expected shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise GeometryError(f"{name}: pose is not finite: {T[:3].tolist()}")
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), atol=1e-6):
        raise GeometryError(f"{name}: bottom row must be (0, 0, 0, 1), got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0:
        raise GeometryError(f"{name}: rotation block is not a rotation matrix: {R.tolist()}")
    return T


def check_intrinsics(K_33: np.ndarray, name: str = "K") -> np.ndarray:
    """Return ``K_33`` as float64 (3, 3) or raise :class:`GeometryError` (pixels)."""
    K = np.asarray(K_33, dtype=np.float64)
    if K.shape != (3, 3):
        raise GeometryError(f"{name}: expected shape (3, 3), got {K.shape}")
    if not np.all(np.isfinite(K)):
        raise GeometryError(f"{name}: intrinsics are not finite: {K.tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise GeometryError(f"{name}: focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    return K


def invert_pose(a_T_b: np.ndarray) -> np.ndarray:
    """Invert a rigid transform: returns ``b_T_a``."""
    T = np.asarray(a_T_b, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def relative_pose(world_T_ref: np.ndarray, world_T_src: np.ndarray) -> np.ndarray:
    """Pose of the reference camera in the source (neighbour) camera: ``src_T_ref``.

    ``X_src = src_T_ref @ X_ref``, metres. This is the (R, t) "with respect to
    the neighbour frame" of the paper's homography (Sec. 3.2).
    """
    return invert_pose(world_T_src) @ np.asarray(world_T_ref, dtype=np.float64)


def mirror_intrinsics(K_33: np.ndarray, width: int) -> np.ndarray:
    """Pixel intrinsics of a ``width``-px image flipped left-right (column ``u`` -> ``W - 1 - u``).

    ``cx`` becomes ``W - 1 - cx`` and the skew changes sign, for the camera whose x axis is mirrored
    (:data:`MIRROR_X_44`).
    """
    K = np.array(K_33, dtype=np.float64)
    K[0, 2] = width - 1 - K[0, 2]
    K[0, 1] = -K[0, 1]
    return K


def scale_intrinsics(K_33: np.ndarray, from_hw: tuple[int, int], to_hw: tuple[int, int]) -> np.ndarray:
    """Scale pixel intrinsics from image size ``from_hw`` to ``to_hw`` (H, W).

    Uses the pixel-corner convention of ``cv2.resize``: a pixel centre ``u``
    maps to ``(u + 0.5) * s - 0.5``.
    """
    K = np.asarray(K_33, dtype=np.float64).copy()
    sy = to_hw[0] / from_hw[0]
    sx = to_hw[1] / from_hw[1]
    K[0, 0] *= sx
    K[0, 1] *= sx
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 1] *= sy
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return K
