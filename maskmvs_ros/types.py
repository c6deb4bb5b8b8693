"""Plain data records shared by the core, the converters, replay and the node, and the naming conventions.

Conventions (the whole package follows them; the README repeats them):

- **Shape suffixes.** An array's name ends with its shape, one letter or digit per axis: ``b`` batch,
  ``n`` neighbour (source) views, ``d`` planes (depth hypotheses), ``c`` channels (any number), ``h`` / ``w``
  image height / width, ``p`` points (pixels flattened, ``H*W``), a digit that fixed size. So ``image_hw3``
  is an (H, W, 3) image, ``depth_hw`` an (H, W) map, ``ref_b3hw`` a batch of RGB references,
  ``warped_bnd3hw`` every neighbour warped onto every plane, ``K_33`` a 3x3 matrix, ``K_b33`` a batch of
  them, ``poses_n44`` N 4x4 poses, ``xyz_n3`` N points. Scalars and lists carry no suffix.
- **Frames.** ``a_T_b`` maps coordinates in frame ``b`` to frame ``a`` (4x4, metres): ``world_T_cam`` is
  the camera's pose in the world, ``src_T_ref`` takes reference-camera points into a source camera.
  Camera frames are optical frames (REP 103: x right, y down, z forward); a pose is ``world_T_cam``
  (camera-to-world) unless a parameter says otherwise (``camera_extrinsic``, ``pose_is_body_frame``).
- **Units.** Metres, seconds, pixels; a name whose unit is not obvious says it (``max_gap_s``,
  ``plane_min_depth_m``, ``max_rotation_deg``). Intrinsics ``K_33`` are in pixels for the image they
  travel with. Depth is float32 metres with NaN where invalid (REP 118). Stamps are integer nanoseconds
  (``stamp_ns``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PosedImage", "SequenceFrame"]


@dataclass(frozen=True)
class PosedImage:
    """One RGB image with its intrinsics and camera-to-world pose.

    Attributes:
        image_hw3: uint8 RGB image, shape (H, W, 3).
        K_33: float64 pinhole intrinsics in pixels for this image size.
        world_T_cam: float64 (4, 4) camera-to-world pose, metres.
        stamp_ns: acquisition time in integer nanoseconds.
    """

    image_hw3: np.ndarray
    K_33: np.ndarray
    world_T_cam: np.ndarray
    stamp_ns: int = 0


@dataclass(frozen=True)
class SequenceFrame:
    """One frame of a posed RGB-D sequence (synthetic or converted dataset).

    Attributes:
        stamp_ns: integer nanoseconds.
        image_hw3: uint8 RGB, (H, W, 3).
        K_33: float64 intrinsics in pixels.
        world_T_cam: float64 (4, 4) camera-to-world, metres. May contain NaN
            where tracking was lost (synthetic robustness sequences).
        depth_hw: float32 ground-truth depth in metres, NaN where invalid,
            or None when the source has no depth.
    """

    stamp_ns: int
    image_hw3: np.ndarray
    K_33: np.ndarray
    world_T_cam: np.ndarray
    depth_hw: np.ndarray | None = None
