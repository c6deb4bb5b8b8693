"""TUM RGB-D benchmark reader (Sturm et al., IROS 2012), two layouts.

Standard layout (as downloaded, ``rgbd_dataset_freiburgN_*``)::

    rgb.txt, depth.txt     "timestamp filename" lines, '#' comments
    groundtruth.txt        "timestamp tx ty tz qx qy qz qw" (camera-to-world, m, Hamilton, w last)
    rgb/*.png, depth/*.png depth = value / 5000 m, 0 invalid, registered to RGB

Each rgb frame is associated with the nearest depth image within
``max_dt_s`` (0.02 s, as TUM's ``associate.py``) and with a pose linearly
interpolated (translation) / slerped (rotation) between the two groundtruth
samples around its stamp; frames without a match are dropped, counted per
:class:`DropReason` and logged.

Indexed layout (e.g. ``shared/data/tum-fr3-cabinet``)::

    rgb/NNNN.jpg, depth/NNNN.png   frame i, depth = value / 5000 m
    groundtruth.txt                line i holds the stamp and pose of frame i

Intrinsics: the ``K_33`` argument, else ``camera-intrinsics.txt`` /
``intrinsics.txt`` in the folder (3x3 or fx fy cx cy), else the freiburg
sensor named in the folder name; the indexed layout defaults to fr3. Stamps
come from the files.
"""

from __future__ import annotations

import enum
import logging
import re
from collections import Counter
from pathlib import Path

import numpy as np

from maskmvs_ros.data.datasets.common import (
    FrameRecord,
    FrameSequence,
    K_from_fx_fy_cx_cy,
    pose_from_tum,
    read_intrinsics_file,
    seconds_text_to_ns,
)
from maskmvs_ros.errors import DataError

__all__ = [
    "TUM_K",
    "DropReason",
    "TumLayout",
    "detect_layout",
    "load_tum",
    "read_tum_lines",
    "slerp_pose",
]

_log = logging.getLogger(__name__)

TUM_K: dict[int, np.ndarray] = {
    1: K_from_fx_fy_cx_cy(517.3, 516.5, 318.6, 255.3),
    2: K_from_fx_fy_cx_cy(520.9, 521.0, 325.1, 249.7),
    3: K_from_fx_fy_cx_cy(535.4, 539.2, 320.1, 247.6),
}
"""Calibrated intrinsics (px) of the freiburg 1/2/3 sensors (fr1/fr2 images are distorted)."""

TUM_DEPTH_SCALE = 5000.0
_INTRINSICS_FILES = ("camera-intrinsics.txt", "intrinsics.txt")
_INDEX_RE = re.compile(r"^(\d+)\.(jpg|png)$")


class TumLayout(enum.Enum):
    """Which TUM folder layout was found."""

    STANDARD = "standard"
    INDEXED = "indexed"


class DropReason(enum.Enum):
    """Why a TUM rgb frame was left out during association."""

    NO_DEPTH_WITHIN_TOLERANCE = "no depth image within max_dt_s"
    NO_POSE_WITHIN_TOLERANCE = "no groundtruth pose around the stamp"


def read_tum_lines(path: Path, min_fields: int) -> list[list[str]]:
    """Split a TUM text file into whitespace fields, skipping blanks and '#' comments."""
    try:
        text = path.read_text()
    except OSError as err:
        raise DataError(f"cannot read TUM file {str(path)!r}: {err.strerror}") from err
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if len(fields) < min_fields:
            raise DataError(f"{str(path)!r} line {number} has {len(fields)} fields, expected {min_fields}: {line!r}")
        rows.append(fields)
    return rows


def _read_groundtruth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (ns, int64) and poses (N, 7: tx ty tz qx qy qz qw) of a groundtruth file."""
    rows = read_tum_lines(path, 8)
    stamps_ns = np.array([seconds_text_to_ns(r[0]) for r in rows], dtype=np.int64)
    try:
        poses_n7 = np.array([[float(v) for v in r[1:8]] for r in rows], dtype=np.float64)
    except ValueError as err:
        raise DataError(f"{str(path)!r} holds a non-numeric pose value: {err}") from err
    return stamps_ns, poses_n7.reshape(-1, 7)


def slerp_pose(a_7: np.ndarray, b_7: np.ndarray, u: float) -> np.ndarray:
    """Interpolate TUM poses (tx ty tz qx qy qz qw) at fraction ``u`` in [0, 1].

    Translation is linear; rotation is spherical-linear on the shorter arc.
    Returns world_T_cam (4, 4, metres).
    """
    qa = a_7[3:] / np.linalg.norm(a_7[3:])
    qb = b_7[3:] / np.linalg.norm(b_7[3:])
    dot = float(np.dot(qa, qb))
    if dot < 0.0:
        qb, dot = -qb, -dot
    if dot > 0.9995:
        q = qa + u * (qb - qa)
    else:
        theta = np.arccos(dot)
        q = (np.sin((1 - u) * theta) * qa + np.sin(u * theta) * qb) / np.sin(theta)
    t = (1 - u) * a_7[:3] + u * b_7[:3]
    return pose_from_tum(np.concatenate([t, q]))


def _pose_at(
    stamps_ns: np.ndarray, poses_n7: np.ndarray, t_ns: int, max_dt_ns: int, max_gap_ns: int
) -> np.ndarray | None:
    """world_T_cam at ``t_ns`` from groundtruth samples, or None if not covered."""
    i1 = int(np.searchsorted(stamps_ns, t_ns, side="left"))
    if i1 < len(stamps_ns) and stamps_ns[i1] == t_ns:
        return pose_from_tum(poses_n7[i1])
    i0 = i1 - 1
    if 0 <= i0 and i1 < len(stamps_ns) and stamps_ns[i1] - stamps_ns[i0] <= max_gap_ns:
        u = (t_ns - stamps_ns[i0]) / (stamps_ns[i1] - stamps_ns[i0])
        return slerp_pose(poses_n7[i0], poses_n7[i1], float(u))
    for i in (i0, i1):  # outside the covered span: accept a sample within max_dt
        if 0 <= i < len(stamps_ns) and abs(int(stamps_ns[i]) - t_ns) <= max_dt_ns:
            return pose_from_tum(poses_n7[i])
    return None


def _standard_records(root: Path, max_dt_s: float, max_pose_gap_s: float) -> list[FrameRecord]:
    rgb_rows = read_tum_lines(root / "rgb.txt", 2)
    depth_rows = read_tum_lines(root / "depth.txt", 2) if (root / "depth.txt").exists() else []
    gt_stamps, gt_poses = _read_groundtruth(root / "groundtruth.txt")
    order = np.argsort(gt_stamps, kind="stable")
    gt_stamps, gt_poses = gt_stamps[order], gt_poses[order]
    depth_stamps = np.array([seconds_text_to_ns(r[0]) for r in depth_rows], dtype=np.int64)
    depth_order = np.argsort(depth_stamps, kind="stable")
    depth_stamps = depth_stamps[depth_order]
    depth_files = [depth_rows[i][1] for i in depth_order]
    max_dt_ns, max_gap_ns = round(max_dt_s * 1e9), round(max_pose_gap_s * 1e9)

    records: list[FrameRecord] = []
    dropped: Counter[DropReason] = Counter()
    for index, (stamp_text, rgb_file, *_) in enumerate(rgb_rows):
        t_ns = seconds_text_to_ns(stamp_text)
        depth_path = None
        if len(depth_stamps):
            j = int(np.searchsorted(depth_stamps, t_ns))
            candidates = [k for k in (j - 1, j) if 0 <= k < len(depth_stamps)]
            k = min(candidates, key=lambda k: abs(int(depth_stamps[k]) - t_ns))
            if abs(int(depth_stamps[k]) - t_ns) <= max_dt_ns:
                depth_path = root / depth_files[k]
        if depth_path is None:
            dropped[DropReason.NO_DEPTH_WITHIN_TOLERANCE] += 1
            continue
        world_T_cam = _pose_at(gt_stamps, gt_poses, t_ns, max_dt_ns, max_gap_ns)
        if world_T_cam is None:
            dropped[DropReason.NO_POSE_WITHIN_TOLERANCE] += 1
            continue
        records.append(FrameRecord(t_ns, root / rgb_file, depth_path, world_T_cam, index))
    for reason, count in dropped.items():
        _log.warning("TUM %s: dropped %d of %d rgb frames: %s", root, count, len(rgb_rows), reason.value)
    return records


def _indexed_records(root: Path) -> list[FrameRecord]:
    images = sorted((int(m.group(1)), p) for p in (root / "rgb").iterdir() if (m := _INDEX_RE.match(p.name)))
    if not images:
        raise DataError(f"TUM folder {str(root)!r}: rgb/ holds no NNNN.jpg / NNNN.png files")
    gt_stamps, gt_poses = _read_groundtruth(root / "groundtruth.txt")
    records = []
    for number, image_path in images:
        if number >= len(gt_stamps):
            raise DataError(
                f"TUM folder {str(root)!r}: frame {image_path.name} has no line {number} in "
                f"groundtruth.txt ({len(gt_stamps)} lines)"
            )
        depth_path = root / "depth" / f"{image_path.stem}.png"
        records.append(
            FrameRecord(
                stamp_ns=int(gt_stamps[number]),
                image_path=image_path,
                depth_path=depth_path if depth_path.exists() else None,
                world_T_cam=pose_from_tum(gt_poses[number]),
                source_index=number,
            )
        )
    return records


def detect_layout(root: Path) -> TumLayout:
    """Tell the standard TUM layout (rgb.txt) from the indexed one (rgb/NNNN.jpg)."""
    if not root.is_dir():
        raise DataError(f"TUM folder {str(root)!r} does not exist or is not a directory")
    if not (root / "groundtruth.txt").exists():
        raise DataError(f"TUM folder {str(root)!r} has no groundtruth.txt")
    if (root / "rgb.txt").exists():
        return TumLayout.STANDARD
    if (root / "rgb").is_dir():
        return TumLayout.INDEXED
    raise DataError(f"TUM folder {str(root)!r} has neither rgb.txt nor an rgb/ folder")


def _intrinsics(root: Path, layout: TumLayout) -> np.ndarray:
    for name in _INTRINSICS_FILES:
        if (root / name).exists():
            return read_intrinsics_file(root / name)
    match = re.search(r"freiburg([123])", str(root.resolve()))
    if match:
        sensor = int(match.group(1))
    elif layout is TumLayout.INDEXED:
        sensor = 3
    else:
        raise DataError(
            f"TUM folder {str(root)!r}: cannot tell the freiburg sensor from the name and there is "
            "no camera-intrinsics.txt; pass intrinsics (--intrinsics fx,fy,cx,cy)"
        )
    if sensor != 3:
        _log.warning("TUM fr%d images are distorted; depth is estimated on the raw images", sensor)
    return TUM_K[sensor]


def load_tum(
    path: str | Path,
    *,
    frames: slice | None = None,
    size: tuple[int, int] | None = None,
    K_33: np.ndarray | None = None,
    max_dt_s: float = 0.02,
    max_pose_gap_s: float = 0.1,
) -> FrameSequence:
    """Index a TUM RGB-D folder (either layout); frames decode lazily on access.

    Args:
        path: the sequence folder.
        frames: optional slice (Python semantics) over the *associated* frames.
        size: optional output (height, width) in px; K is scaled to match.
        K_33: intrinsics (px) overriding the file / sensor defaults.
        max_dt_s: standard layout, largest rgb-depth (and rgb-pose outside the
            groundtruth span) stamp difference in seconds.
        max_pose_gap_s: standard layout, largest gap between the two groundtruth
            samples a pose is interpolated between, in seconds.
    """
    root = Path(path)
    layout = detect_layout(root)
    if layout is TumLayout.STANDARD:
        records = _standard_records(root, max_dt_s, max_pose_gap_s)
    else:
        records = _indexed_records(root)
    if not records:
        raise DataError(f"TUM folder {str(root)!r}: no frame has both depth and pose")
    K = _intrinsics(root, layout) if K_33 is None else K_33
    chosen = records if frames is None else records[frames]
    return FrameSequence(chosen, K, depth_scale=TUM_DEPTH_SCALE, depth_invalid=(0,), size=size)
