"""Plain data records shared by the core, the converters, replay and the node.

Units and frames: poses are ``world_T_cam``, the camera optical frame
(x right, y down, z forward) expressed in a fixed world frame, in metres.
Intrinsics ``K_33`` are in pixels for the image they travel with. Depth is
float32 metres with NaN where invalid (REP 118). Stamps are integer
nanoseconds.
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
