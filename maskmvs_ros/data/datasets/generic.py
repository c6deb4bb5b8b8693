"""Generic posed RGB-D folder reader: images + optional depth + a poses file + K.

Default layout (every part can be changed)::

    rgb/*          colour images (png/jpg/...), sorted naturally (frame2 < frame10)
    depth/*        optional depth images (16-bit PNG, float TIFF/EXR or .npy),
                   metres = raw / depth_scale (default 1000: millimetres)
    poses.txt      camera-to-world poses, metres, one per image (see PoseFormat)
    K.txt          intrinsics: 3x3 matrix or "fx fy cx cy" (px), or pass K_33

``poses`` may instead be a glob matching one 4x4 text file per frame. Stamps
come from TUM pose lines when present; otherwise they are synthetic,
``1 s + i / rate_hz`` for the i-th image of the folder.
"""

from __future__ import annotations

import enum
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from maskmvs_ros.data.datasets.common import (
    FrameRecord,
    FrameSequence,
    orthonormalize_pose,
    pose_from_tum,
    read_intrinsics_file,
    read_pose_4x4,
    seconds_text_to_ns,
    synthetic_stamp_ns,
)
from maskmvs_ros.errors import DataError

__all__ = ["PoseFormat", "load_generic", "read_poses_file"]

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"})
DEPTH_SUFFIXES = frozenset({".png", ".tif", ".tiff", ".exr", ".pfm", ".npy"})
INTRINSICS_FILES = ("K.txt", "intrinsics.txt", "camera-intrinsics.txt")


class PoseFormat(enum.Enum):
    """Layout of a poses text file (all camera-to-world, metres)."""

    AUTO = "auto"
    """Decide from the number of fields per line: 4, 12, 16 or 8."""
    MATRIX_4X4 = "4x4"
    """4 rows of 4 numbers per frame, or 16 numbers on one line (row-major)."""
    KITTI_3X4 = "3x4"
    """12 numbers per line: the top 3 rows of the 4x4, row-major (KITTI odometry)."""
    TUM = "tum"
    """``timestamp tx ty tz qx qy qz qw`` per line; also gives the stamps."""


def _natural_key(path: Path) -> list[object]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _glob(root: Path, pattern: str, suffixes: Iterable[str]) -> list[Path]:
    allowed = set(suffixes)
    found = [p for p in root.glob(pattern) if p.is_file() and p.suffix.lower() in allowed]
    return sorted(found, key=_natural_key)


def read_poses_file(path: Path, fmt: PoseFormat = PoseFormat.AUTO) -> tuple[np.ndarray, list[int] | None]:
    """Read camera-to-world poses (N, 4, 4, metres) and, for TUM lines, stamps (ns).

    Blank lines and '#' comments are skipped. Non-finite poses become all-NaN.
    """
    try:
        lines = [line.split() for line in path.read_text().splitlines()]
    except OSError as err:
        raise DataError(f"cannot read poses file {str(path)!r}: {err.strerror}") from err
    rows = [fields for fields in lines if fields and not fields[0].startswith("#")]
    if not rows:
        raise DataError(f"poses file {str(path)!r} holds no poses")
    widths = {len(r) for r in rows}
    if fmt is PoseFormat.AUTO:
        by_width = {
            4: PoseFormat.MATRIX_4X4,
            16: PoseFormat.MATRIX_4X4,
            12: PoseFormat.KITTI_3X4,
            8: PoseFormat.TUM,
        }
        if len(widths) != 1 or (width := widths.pop()) not in by_width:
            raise DataError(
                f"poses file {str(path)!r}: cannot infer the format from fields per line "
                f"{sorted({len(r) for r in rows})}; expected 4 or 16 (4x4), 12 (3x4) or 8 (TUM)"
            )
        fmt = by_width[width]
    stamps_ns = [seconds_text_to_ns(r[0]) for r in rows] if fmt is PoseFormat.TUM else None
    try:
        numbers = [[float(v) for v in (r[1:8] if fmt is PoseFormat.TUM else r)] for r in rows]
        if fmt is PoseFormat.TUM:
            poses = np.stack([pose_from_tum(v) for v in numbers])
        elif fmt is PoseFormat.KITTI_3X4:
            top = np.array(numbers, dtype=np.float64).reshape(-1, 3, 4)
            bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (len(top), 1, 4))
            poses = np.concatenate([top, bottom], axis=1)
        else:
            flat = np.array([v for r in numbers for v in r], dtype=np.float64)
            if flat.size % 16:
                raise ValueError(f"{flat.size} numbers is not a whole number of 4x4 matrices")
            poses = flat.reshape(-1, 4, 4)
    except ValueError as err:
        raise DataError(f"poses file {str(path)!r} is not valid {fmt.value} poses: {err}") from err
    where = f"poses file {str(path)!r}"
    poses = np.stack([orthonormalize_pose(p, f"{where} pose {i}") for i, p in enumerate(poses)])
    return poses, stamps_ns


def _find_intrinsics(root: Path, intrinsics_file: str | Path | None) -> np.ndarray:
    if intrinsics_file is not None:
        return read_intrinsics_file(root / intrinsics_file)
    for name in INTRINSICS_FILES:
        if (root / name).exists():
            return read_intrinsics_file(root / name)
    raise DataError(
        f"generic folder {str(root)!r} has none of {list(INTRINSICS_FILES)}; "
        "pass intrinsics (--intrinsics fx,fy,cx,cy or --intrinsics-file)"
    )


def load_generic(
    path: str | Path,
    *,
    images: str = "rgb/*",
    depths: str | None = "depth/*",
    poses: str = "poses.txt",
    pose_format: PoseFormat = PoseFormat.AUTO,
    K_33: np.ndarray | None = None,
    intrinsics_file: str | Path | None = None,
    depth_scale: float = 1000.0,
    depth_invalid: Iterable[float] = (0,),
    rate_hz: float = 30.0,
    frames: slice | None = None,
    size: tuple[int, int] | None = None,
) -> FrameSequence:
    """Index a generic posed RGB-D folder; frames decode lazily on access.

    Args:
        path: the folder; globs and files below are relative to it.
        images: glob of colour images.
        depths: glob of depth images; None (or no match) means no depth.
        poses: poses text file, or a glob of one 4x4 file per frame.
        pose_format: layout of the poses file.
        K_33: intrinsics (px) for the images on disk; else read from
            ``intrinsics_file`` or the first of K.txt, intrinsics.txt,
            camera-intrinsics.txt.
        intrinsics_file: file with the 3x3 K (px), relative to ``path``.
        depth_scale: raw depth units per metre.
        depth_invalid: raw depth values meaning "no measurement".
        rate_hz: synthetic stamp rate when the poses carry no stamps.
        frames: optional slice (Python semantics) over the sorted images.
        size: optional output (height, width) in px; K is scaled to match.
    """
    root = Path(path)
    if not root.is_dir():
        raise DataError(f"generic folder {str(root)!r} does not exist or is not a directory")
    image_paths = _glob(root, images, IMAGE_SUFFIXES)
    if not image_paths:
        raise DataError(f"generic folder {str(root)!r}: image glob {images!r} matches no images")
    depth_paths: list[Path | None] = [None] * len(image_paths)
    if depths is not None:
        found = _glob(root, depths, DEPTH_SUFFIXES)
        if found and len(found) != len(image_paths):
            raise DataError(
                f"generic folder {str(root)!r}: depth glob {depths!r} matches {len(found)} files "
                f"but image glob {images!r} matches {len(image_paths)}"
            )
        depth_paths = list(found) or depth_paths

    stamps_ns: list[int] | None = None
    if (root / poses).is_file():
        world_T_cams, stamps_ns = read_poses_file(root / poses, pose_format)
    else:
        pose_files = sorted((p for p in root.glob(poses) if p.is_file()), key=_natural_key)
        if not pose_files:
            raise DataError(f"generic folder {str(root)!r}: poses {poses!r} matches no file")
        world_T_cams = np.stack([read_pose_4x4(p) for p in pose_files])
    if len(world_T_cams) != len(image_paths):
        raise DataError(
            f"generic folder {str(root)!r}: poses {poses!r} hold {len(world_T_cams)} poses "
            f"but image glob {images!r} matches {len(image_paths)} images"
        )
    K = _find_intrinsics(root, intrinsics_file) if K_33 is None else K_33
    records = [
        FrameRecord(
            stamp_ns=stamps_ns[i] if stamps_ns is not None else synthetic_stamp_ns(i, rate_hz),
            image_path=image_paths[i],
            depth_path=depth_paths[i],
            world_T_cam=world_T_cams[i],
            source_index=i,
        )
        for i in range(len(image_paths))
    ]
    chosen = records if frames is None else records[frames]
    return FrameSequence(chosen, K, depth_scale=depth_scale, depth_invalid=depth_invalid, size=size)
