"""Microsoft 7-Scenes sequence reader (Shotton et al., CVPR 2013).

Layout of one sequence folder::

    frame-NNNNNN.color.jpg   640x480 RGB
    frame-NNNNNN.depth.png   uint16 millimetres; 0 and 65535 are invalid
    frame-NNNNNN.pose.txt    4x4 camera-to-world, row-major, metres
    camera-intrinsics.txt    optional 3x3 K (default fx = fy = 585, cx = 320, cy = 240)

7-Scenes has no timestamps. Frames get synthetic stamps at ``rate_hz``
(30 Hz, the capture rate) starting at 1 s, computed from the *source* frame
number: ``stamp = 1 s + NNNNNN / rate_hz``, so a subset keeps its original
timing. A pose with non-finite entries (some 7-Scenes frames hold ``-inf``)
becomes all-NaN, i.e. "pose unknown".
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from maskmvs_ros.data.datasets.common import (
    FrameRecord,
    FrameSequence,
    K_from_fx_fy_cx_cy,
    nan_pose,
    read_intrinsics_file,
    read_pose_4x4,
    synthetic_stamp_ns,
)
from maskmvs_ros.errors import DataError

__all__ = ["SEVENSCENES_DEFAULT_K", "load_sevenscenes"]

SEVENSCENES_DEFAULT_K = K_from_fx_fy_cx_cy(585.0, 585.0, 320.0, 240.0)
"""Kinect v1 intrinsics (px) used when ``camera-intrinsics.txt`` is absent."""

DEPTH_SCALE_MM = 1000.0
DEPTH_INVALID_MM = (0, 65535)
_COLOR_RE = re.compile(r"^frame-(\d+)\.color\.(jpg|png)$")


def load_sevenscenes(
    path: str | Path,
    *,
    frames: slice | None = None,
    size: tuple[int, int] | None = None,
    K_33: np.ndarray | None = None,
    rate_hz: float = 30.0,
) -> FrameSequence:
    """Index a 7-Scenes sequence folder; frames decode lazily on access.

    Args:
        path: the sequence folder (``frame-NNNNNN.*`` files).
        frames: optional slice over the frames sorted by number (Python semantics).
        size: optional output (height, width) in px; K is scaled to match.
        K_33: intrinsics in px overriding ``camera-intrinsics.txt`` / the default.
        rate_hz: synthetic stamp rate (see module docstring).

    Returns:
        A :class:`FrameSequence` with ``len()``, indexing and iteration.
    """
    root = Path(path)
    if not root.is_dir():
        raise DataError(f"7-Scenes folder {str(root)!r} does not exist or is not a directory")
    colours = sorted((int(m.group(1)), p) for p in root.iterdir() if (m := _COLOR_RE.match(p.name)))
    if not colours:
        raise DataError(f"7-Scenes folder {str(root)!r} has no frame-NNNNNN.color.jpg files")

    if K_33 is None:
        intrinsics_path = root / "camera-intrinsics.txt"
        K_33 = read_intrinsics_file(intrinsics_path) if intrinsics_path.exists() else SEVENSCENES_DEFAULT_K

    chosen = colours if frames is None else colours[frames]
    records: list[FrameRecord] = []
    for number, colour_path in chosen:
        stem = colour_path.name.rsplit(".color.", 1)[0]
        pose_path = root / f"{stem}.pose.txt"
        depth_path = root / f"{stem}.depth.png"
        records.append(
            FrameRecord(
                stamp_ns=synthetic_stamp_ns(number, rate_hz),
                image_path=colour_path,
                depth_path=depth_path if depth_path.exists() else None,
                world_T_cam=read_pose_4x4(pose_path) if pose_path.exists() else nan_pose(),
                source_index=number,
            )
        )
    return FrameSequence(
        records,
        K_33,
        depth_scale=DEPTH_SCALE_MM,
        depth_invalid=DEPTH_INVALID_MM,
        size=size,
    )
