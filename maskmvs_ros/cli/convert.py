"""``maskmvs convert FORMAT SRC --out BAG``: a dataset folder to a rosbag2 (mcap) bag.

Formats: ``tum`` (standard or indexed TUM RGB-D layout), ``7scenes`` and
``generic`` (images + depth + poses file + K); see
:mod:`maskmvs_ros.data.datasets`. The bag holds ``/camera/image_raw``,
``/camera/camera_info``, ``/camera/pose`` and ``/camera/depth_gt``
(see :func:`maskmvs_ros.bag.write_sequence_bag`).

``--frames A:B[:step]`` selects frames with Python slice semantics over the
dataset's frames in order (``0:10`` the first ten, ``::5`` every fifth,
``--frames=-20:`` the last twenty; write a negative start with ``=``).
7-Scenes has no timestamps: frame N is stamped
``1 s + N / 30 Hz``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from tqdm import tqdm

from maskmvs_ros.bag import write_sequence_bag
from maskmvs_ros.data.datasets import (
    FrameSequence,
    PoseFormat,
    load_generic,
    load_sevenscenes,
    load_tum,
)
from maskmvs_ros.data.datasets.common import (
    parse_frame_slice,
    parse_intrinsics_arg,
    read_intrinsics_file,
)
from maskmvs_ros.errors import DataError

__all__ = ["register", "run", "load_dataset", "FORMATS"]

FORMATS = ("tum", "7scenes", "generic")


def _size(text: str) -> tuple[int, int]:
    """``"HxW"`` in px, e.g. ``240x320``."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise DataError(f"--size must be HxW in px, e.g. 240x320, got {text!r}") from None
    if h < 1 or w < 1:
        raise DataError(f"--size must be positive HxW in px, got {text!r}")
    return h, w


def register(subparsers: Any) -> None:
    """Add the ``convert`` subcommand to the ``maskmvs`` parser."""
    parser = subparsers.add_parser(
        "convert",
        help="convert a TUM / 7-Scenes / generic RGB-D folder into a rosbag2 (mcap) bag",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("format", choices=FORMATS, help="dataset layout")
    parser.add_argument("src", type=Path, help="dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="bag folder to create")
    parser.add_argument("--frames", help="frame selection A:B[:step] (Python slice semantics)")
    parser.add_argument("--intrinsics", help="fx,fy,cx,cy in px (overrides the dataset's file)")
    parser.add_argument("--intrinsics-file", type=Path, help="K file: 3x3 matrix or fx fy cx cy")
    parser.add_argument("--size", help="downscale to HxW px (K scaled, depth nearest-neighbour)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    parser.add_argument("--namespace", default="/camera", help="topic prefix (default /camera)")
    parser.add_argument("--compress", action="store_true", help="zstd-compress the mcap chunks")
    parser.add_argument("--frame-id", default="camera_optical_frame", help="optical frame id")
    parser.add_argument("--world-frame", default="world", help="frame id of the pose topic")
    tum = parser.add_argument_group("tum")
    tum.add_argument("--max-dt", type=float, default=0.02, help="rgb-depth match tolerance, s")
    generic = parser.add_argument_group("generic")
    generic.add_argument("--images", default="rgb/*", help="colour image glob (default rgb/*)")
    generic.add_argument("--depths", default="depth/*", help="depth glob (default depth/*)")
    generic.add_argument("--no-depth", action="store_true", help="ignore depth images")
    generic.add_argument("--poses", default="poses.txt", help="poses file or per-frame glob")
    generic.add_argument("--pose-format", choices=[f.value for f in PoseFormat], default=PoseFormat.AUTO.value)
    generic.add_argument("--depth-scale", type=float, default=1000.0, help="raw depth units per m")
    generic.add_argument("--rate", type=float, default=30.0, help="synthetic stamp rate, Hz")
    parser.set_defaults(func=run)


def load_dataset(args: argparse.Namespace) -> FrameSequence:
    """The lazy frame sequence that ``args`` describe."""
    frames = parse_frame_slice(args.frames) if args.frames else None
    size = _size(args.size) if args.size else None
    if args.intrinsics:
        K_33 = parse_intrinsics_arg(args.intrinsics)
    elif args.intrinsics_file is not None:
        K_33 = read_intrinsics_file(args.intrinsics_file)
    else:
        K_33 = None
    if args.format == "tum":
        return load_tum(args.src, frames=frames, size=size, K_33=K_33, max_dt_s=args.max_dt)
    if args.format == "7scenes":
        return load_sevenscenes(args.src, frames=frames, size=size, K_33=K_33)
    return load_generic(
        args.src,
        images=args.images,
        depths=None if args.no_depth else args.depths,
        poses=args.poses,
        pose_format=PoseFormat(args.pose_format),
        K_33=K_33,
        depth_scale=args.depth_scale,
        rate_hz=args.rate,
        frames=frames,
        size=size,
    )


def run(args: argparse.Namespace) -> int:
    """Convert; 0 on success. User errors raise DataError / BagError (exit 2 in main)."""
    sequence = load_dataset(args)
    if len(sequence) == 0:
        raise DataError(f"--frames {args.frames!r} selects no frames of {str(args.src)!r}")
    with tqdm(total=len(sequence), unit="frame", disable=args.quiet, desc="convert") as bar:
        count = write_sequence_bag(
            args.out,
            sequence,
            overwrite=args.overwrite,
            frame_id=args.frame_id,
            world_frame=args.world_frame,
            namespace=args.namespace,
            progress=bar.update,
            compress=args.compress,
        )
    if not args.quiet:
        print(f"wrote {count} frames from {args.src} to {args.out}")
    return 0
