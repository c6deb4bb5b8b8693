"""Shared pieces of the dataset readers: frame records, lazy loading, resizing.

Every reader (TUM, 7-Scenes, generic) first builds a list of
:class:`FrameRecord` (file paths, stamp, pose) without touching image data,
then wraps it in a :class:`FrameSequence`, which decodes a frame only when it
is indexed or iterated. Frames come out as
:class:`~maskmvs_ros.types.SequenceFrame`: uint8 RGB, float32 depth in metres
with NaN invalid, float64 ``K_33`` in pixels for the returned image size, and
``world_T_cam`` camera-to-world in metres (camera optical frame).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import overload

import cv2
import numpy as np

from maskmvs_ros.core.geometry.poses import scale_intrinsics
from maskmvs_ros.errors import DataError
from maskmvs_ros.msgs.errors import AdapterError
from maskmvs_ros.msgs.pose import matrix_from_xyz_quat
from maskmvs_ros.types import SequenceFrame

__all__ = [
    "FrameRecord",
    "FrameSequence",
    "K_from_fx_fy_cx_cy",
    "parse_frame_slice",
    "parse_intrinsics_arg",
    "read_intrinsics_file",
    "pose_from_tum",
    "seconds_text_to_ns",
    "scale_intrinsics",
    "synthetic_stamp_ns",
    "read_rgb",
    "read_depth_m",
    "read_pose_4x4",
    "orthonormalize_pose",
    "nan_pose",
    "select",
]

SYNTHETIC_START_NS = 1_000_000_000
"""First synthetic stamp (1 s) for datasets without timestamps."""


@dataclass(frozen=True)
class FrameRecord:
    """Where one frame's data lives; nothing is decoded yet.

    Attributes:
        stamp_ns: acquisition time, integer nanoseconds.
        image_path: colour image file (any format cv2 reads).
        depth_path: depth image (16-bit PNG, float TIFF/EXR or ``.npy``), or None.
        world_T_cam: (4, 4) float64 camera-to-world pose in metres; all NaN if unknown.
        source_index: frame number in the source dataset (file number or line).
    """

    stamp_ns: int
    image_path: Path
    depth_path: Path | None
    world_T_cam: np.ndarray
    source_index: int


class FrameSequence(Sequence[SequenceFrame]):
    """Lazy, indexable sequence of :class:`SequenceFrame` read from disk.

    Args:
        records: the frames, in playback order.
        K_33: float64 (3, 3) intrinsics in pixels for the images on disk.
        depth_scale: raw depth units per metre (1000 for mm PNGs, 5000 for TUM).
        depth_invalid: raw depth values that mean "no measurement".
        size: optional output (height, width) in px; images are resized with
            area interpolation, depth with exact nearest neighbour, and K is
            scaled consistently (see :func:`scale_intrinsics`).
    """

    def __init__(
        self,
        records: Sequence[FrameRecord],
        K_33: np.ndarray,
        *,
        depth_scale: float,
        depth_invalid: Iterable[float] = (0,),
        size: tuple[int, int] | None = None,
    ) -> None:
        K_33 = np.asarray(K_33, dtype=np.float64)
        if K_33.shape != (3, 3) or not np.all(np.isfinite(K_33)):
            raise DataError(f"K_33 must be a finite (3, 3) matrix, got {K_33.tolist()!r}")
        if not depth_scale > 0:
            raise DataError(f"depth_scale must be > 0 raw units per metre, got {depth_scale!r}")
        if size is not None and (len(size) != 2 or min(size) < 1):
            raise DataError(f"size must be (height, width) in px >= 1, got {size!r}")
        self.records: list[FrameRecord] = list(records)
        self.K_33 = K_33
        self.depth_scale = float(depth_scale)
        self.depth_invalid = tuple(float(v) for v in depth_invalid)
        self.size = None if size is None else (int(size[0]), int(size[1]))

    def __len__(self) -> int:
        return len(self.records)

    @overload
    def __getitem__(self, index: int) -> SequenceFrame: ...

    @overload
    def __getitem__(self, index: slice) -> FrameSequence: ...

    def __getitem__(self, index: int | slice) -> SequenceFrame | FrameSequence:
        if isinstance(index, slice):
            return FrameSequence(
                self.records[index],
                self.K_33,
                depth_scale=self.depth_scale,
                depth_invalid=self.depth_invalid,
                size=self.size,
            )
        return self.load(self.records[index])

    def __iter__(self) -> Iterator[SequenceFrame]:
        for record in self.records:
            yield self.load(record)

    def load(self, record: FrameRecord) -> SequenceFrame:
        """Decode one record into a :class:`SequenceFrame` (RGB, metres, NaN invalid)."""
        image_hw3 = read_rgb(record.image_path)
        depth_hw = None
        if record.depth_path is not None:
            depth_hw = read_depth_m(record.depth_path, self.depth_scale, self.depth_invalid)
            if depth_hw.shape != image_hw3.shape[:2]:
                raise DataError(
                    f"depth {record.depth_path} has shape {depth_hw.shape}, "
                    f"but image {record.image_path} has shape {image_hw3.shape[:2]}"
                )
        K_33 = self.K_33
        if self.size is not None and self.size != image_hw3.shape[:2]:
            h, w = self.size
            K_33 = scale_intrinsics(K_33, image_hw3.shape[:2], self.size)
            image_hw3 = cv2.resize(image_hw3, (w, h), interpolation=cv2.INTER_AREA)
            if depth_hw is not None:
                depth_hw = cv2.resize(depth_hw, (w, h), interpolation=cv2.INTER_NEAREST_EXACT)
        return SequenceFrame(
            stamp_ns=record.stamp_ns,
            image_hw3=np.ascontiguousarray(image_hw3),
            K_33=K_33.copy(),
            world_T_cam=record.world_T_cam.copy(),
            depth_hw=depth_hw,
        )


def read_rgb(path: Path) -> np.ndarray:
    """Read a colour image as uint8 RGB (H, W, 3); DataError if unreadable."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(f"cannot read image file {str(path)!r} (missing or not an image)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_depth_m(path: Path, depth_scale: float, invalid: Sequence[float]) -> np.ndarray:
    """Read a depth image and return float32 metres (H, W), NaN where invalid.

    Integer and float images are both divided by ``depth_scale`` (raw units
    per metre); non-finite and ``invalid`` raw values become NaN.
    """
    if path.suffix == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise DataError(f"cannot read depth file {str(path)!r}: {err}") from err
    else:
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise DataError(f"cannot read depth file {str(path)!r} (missing or not an image)")
    if raw.ndim != 2:
        raise DataError(f"depth file {str(path)!r} must be single-channel, got shape {raw.shape}")
    bad = ~np.isfinite(raw) if raw.dtype.kind == "f" else np.zeros(raw.shape, dtype=bool)
    for value in invalid:
        bad |= raw == value
    depth_hw = (raw.astype(np.float64) / depth_scale).astype(np.float32)
    depth_hw[bad] = np.nan
    return depth_hw


def K_from_fx_fy_cx_cy(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Pinhole intrinsics (px) as a float64 (3, 3) matrix."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def parse_intrinsics_arg(text: str) -> np.ndarray:
    """Parse ``"fx,fy,cx,cy"`` (px) into K_33; DataError naming the text if malformed."""
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 4 or not all(np.isfinite(values)) or values[0] <= 0 or values[1] <= 0:
        raise DataError(f"intrinsics must be 'fx,fy,cx,cy' in px with fx, fy > 0, got {text!r}")
    return K_from_fx_fy_cx_cy(*values)


def read_intrinsics_file(path: Path) -> np.ndarray:
    """Read K_33 (px) from a text file: a 3x3 matrix, or the four numbers fx fy cx cy."""
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except (OSError, ValueError) as err:
        raise DataError(f"cannot read intrinsics file {str(path)!r}: {err}") from err
    if values.size == 9:
        K_33 = values.reshape(3, 3)
    elif values.size == 4:
        K_33 = K_from_fx_fy_cx_cy(*values)
    else:
        raise DataError(
            f"intrinsics file {str(path)!r} must hold 9 (3x3 K) or 4 (fx fy cx cy) numbers, got {values.size}"
        )
    if not np.all(np.isfinite(K_33)) or K_33[0, 0] <= 0 or K_33[1, 1] <= 0:
        raise DataError(f"intrinsics file {str(path)!r} holds an invalid K: {K_33.tolist()!r}")
    return K_33


def parse_frame_slice(text: str) -> slice:
    """Parse ``"A:B[:step]"`` with Python slice semantics (parts may be empty or negative).

    Examples: ``"0:10"`` first ten frames, ``"::5"`` every fifth, ``"-20:"`` the last 20.
    """
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise DataError(f"frames must be 'A:B' or 'A:B:step' (Python slice), got {text!r}")
    try:
        values = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise DataError(f"frames must hold integers, 'A:B' or 'A:B:step', got {text!r}") from None
    if len(values) == 3 and values[2] == 0:
        raise DataError(f"frames step must not be 0, got {text!r}")
    return slice(*values)


def seconds_text_to_ns(text: str) -> int:
    """Exact integer nanoseconds from a decimal seconds string such as ``"1341841278.8427"``."""
    try:
        return int(Decimal(text) * 1_000_000_000)
    except (InvalidOperation, ValueError):
        raise DataError(f"timestamp must be decimal seconds, got {text!r}") from None


def synthetic_stamp_ns(index: int, rate_hz: float, start_ns: int = SYNTHETIC_START_NS) -> int:
    """Stamp (ns) of frame ``index`` for datasets without time: ``start + index / rate``."""
    if not rate_hz > 0:
        raise DataError(f"rate_hz must be > 0, got {rate_hz!r}")
    return start_ns + round(index * 1e9 / rate_hz)


def pose_from_tum(values: Sequence[float] | np.ndarray) -> np.ndarray:
    """world_T_cam (4, 4, metres) from TUM ``tx ty tz qx qy qz qw`` (camera-to-world)."""
    try:
        return matrix_from_xyz_quat(values[:3], values[3:7])
    except AdapterError as err:
        raise DataError(f"invalid TUM pose (tx ty tz qx qy qz qw) {list(values)!r}: {err}") from err


ROTATION_TOLERANCE = 1e-2
"""Largest |R^T R - I| entry accepted (and then corrected) in a pose read from a file."""


def orthonormalize_pose(world_T_cam: np.ndarray, source: str) -> np.ndarray:
    """Replace the rotation block by the nearest rotation (SVD); NaN poses pass through.

    Dataset poses are often stored with few digits (7-Scenes rotations are off
    orthonormal by up to 4e-4), which would make a bag's quaternion and the
    iterator's matrix disagree. A block that is not close to a rotation
    (``ROTATION_TOLERANCE``) or is a reflection raises DataError naming ``source``.
    """
    if not np.all(np.isfinite(world_T_cam)):
        return nan_pose()
    R = world_T_cam[:3, :3]
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
        raise DataError(
            f"{source}: rotation block is not a rotation (|R^T R - I| = {error:.3g}, "
            f"det = {np.linalg.det(R):.3g}): {world_T_cam.tolist()}"
        )
    U, _, Vt = np.linalg.svd(R)
    fixed = world_T_cam.copy()
    fixed[:3, :3] = U @ Vt
    fixed[3] = (0.0, 0.0, 0.0, 1.0)
    return fixed


def read_pose_4x4(path: Path) -> np.ndarray:
    """Read a 4x4 camera-to-world pose (metres) from a whitespace-separated text file.

    Non-finite entries (7-Scenes marks lost tracking with ``-inf``) make the
    whole pose NaN ("unknown"); the rotation is re-orthonormalised
    (:func:`orthonormalize_pose`).
    """
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except (OSError, ValueError) as err:
        raise DataError(f"cannot read pose file {str(path)!r}: {err}") from err
    if values.size != 16:
        raise DataError(f"pose file {str(path)!r} must hold 16 numbers (4x4), got {values.size}")
    return orthonormalize_pose(values.reshape(4, 4), f"pose file {str(path)!r}")


def nan_pose() -> np.ndarray:
    """A (4, 4) all-NaN pose: "no pose known for this frame"."""
    return np.full((4, 4), np.nan)


def select(records: list[FrameRecord], frames: slice | None) -> list[FrameRecord]:
    """Apply an optional frame slice (Python semantics) to the record list."""
    return records if frames is None else records[frames]
