"""``maskmvs planes``: a histogram-based plane set (paper Sec. 3.1) from a folder of depth images."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from maskmvs_ros.errors import DataError

__all__ = ["register", "run", "read_depth_file"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``planes`` subcommand."""
    p = subparsers.add_parser("planes", help="compute histogram-based depth planes from depth images")
    p.add_argument("depth_dir", help="folder of depth images: 16-bit PNG (see --scale) or .npy (metres)")
    p.add_argument("--out", required=True, help="output planes YAML")
    p.add_argument(
        "--scale",
        type=float,
        default=0.001,
        help="metres per PNG unit (0.001 for millimetres, 0.0002 for TUM's 1/5000)",
    )
    p.add_argument("--glob", default="*", help="file name pattern inside depth_dir (default all .png/.npy)")
    p.add_argument("--num-planes", type=int, default=16)
    p.add_argument("--theta-min", type=float, default=0.1)
    p.add_argument("--theta-max", type=float, default=1.0)
    p.add_argument("--bins", type=int, default=200)
    p.add_argument("--d-max", type=float, default=0.0, help="histogram range [0, d_max] m (0 = largest depth seen)")
    p.add_argument("--invalid", type=float, action="append", help="PNG values meaning invalid (default 0 and 65535)")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=run)


def read_depth_file(path: Path, scale: float, invalid: list[float]) -> np.ndarray:
    """Depth in metres (NaN invalid) from a 16-bit PNG or a .npy file."""
    if path.suffix == ".npy":
        d = np.load(path, allow_pickle=False).astype(np.float64)
        d[~np.isfinite(d) | (d <= 0)] = np.nan
        return d
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 2:
        raise DataError(f"depth image {str(path)!r}: not a single-channel image")
    d = raw.astype(np.float64) * scale
    for v in invalid:
        d[raw == v] = np.nan
    return d


def run(args: argparse.Namespace) -> int:
    """Accumulate the histogram and write the plane set."""
    from maskmvs_ros.core.planes import DepthHistogram, histogram_planes, save_planes

    root = Path(args.depth_dir)
    if not root.is_dir():
        raise DataError(f"depth_dir: {str(root)!r} is not a folder")
    files = sorted(p for p in root.glob(args.glob) if p.suffix in (".png", ".npy"))
    if not files:
        raise DataError(f"depth_dir: no .png or .npy files matching {args.glob!r} in {str(root)!r}")
    if args.scale <= 0:
        raise DataError(f"--scale: must be > 0 m per unit, got {args.scale}")
    invalid = args.invalid if args.invalid is not None else [0, 65535]
    depths = [read_depth_file(p, args.scale, invalid) for p in files]
    d_max = args.d_max or max(float(np.nanmax(d)) for d in depths if np.isfinite(d).any()) * 1.0001
    hist = DepthHistogram(d_max=d_max, bins=args.bins)
    for d in depths:
        hist.add(d)
    planes = histogram_planes(hist, args.num_planes, args.theta_min, args.theta_max)
    save_planes(
        args.out,
        planes,
        overwrite=args.overwrite,
        method="histogram",
        source=str(root),
        files=len(files),
        bins=args.bins,
        theta_min=args.theta_min,
        theta_max=args.theta_max,
        d_max=float(d_max),
    )
    print(f"wrote {args.out}: " + ", ".join(f"{d:.3f}" for d in planes) + " m")
    return 0
