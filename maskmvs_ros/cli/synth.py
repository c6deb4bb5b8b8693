"""``maskmvs synth --out BAG``: a synthetic posed RGB-D sequence to a rosbag2 (mcap) bag.

Renders a procedural scene (:mod:`maskmvs_ros.data.synthetic`) along a camera
trajectory and writes ``/camera/image_raw``, ``/camera/camera_info``,
``/camera/pose`` and ``/camera/depth_gt`` (exact z-depth, metres, NaN where
no surface) with :func:`maskmvs_ros.bag.write_sequence_bag`. The same
``--seed`` and options give the same bag. With ``--tracking-loss`` some
frames carry no pose (about 10 % at 1/3 and 5 % at 2/3 of the sequence).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from tqdm import tqdm

from maskmvs_ros.bag import write_sequence_bag
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.data.synthetic.trajectories import default_tracking_loss

__all__ = ["register", "run", "config_from_args"]


def register(subparsers: Any) -> None:
    """Add the ``synth`` subcommand to the ``maskmvs`` parser."""
    parser = subparsers.add_parser(
        "synth",
        help="render a synthetic posed RGB-D sequence into a rosbag2 (mcap) bag",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d = SyntheticConfig()
    parser.add_argument("--out", type=Path, required=True, help="bag folder to create")
    parser.add_argument("--frames", type=int, default=d.frames, help=f"number of frames (default {d.frames})")
    parser.add_argument("--profile", default=d.profile.value, help="indoor (0.3-10 m) or outdoor (1-80 m)")
    parser.add_argument(
        "--trajectory",
        default=d.trajectory.value,
        help="handheld, forward, sideways, rotation or orbit (default handheld)",
    )
    parser.add_argument("--tracking-loss", action="store_true", help="drop the pose of some frame segments")
    parser.add_argument("--seed", type=int, default=d.seed, help="random seed (default 0)")
    parser.add_argument("--width", type=int, default=d.width, help=f"image width, px (default {d.width})")
    parser.add_argument("--height", type=int, default=d.height, help=f"image height, px (default {d.height})")
    parser.add_argument("--focal", type=float, default=None, help="focal length fx = fy, px (default 0.9 * width)")
    parser.add_argument("--fps", type=float, default=d.fps, help=f"frame rate, Hz (default {d.fps:g})")
    parser.add_argument("--min-depth", type=float, default=None, help="near depth, m (default: profile's)")
    parser.add_argument("--max-depth", type=float, default=None, help="far depth, m (default: profile's x room scale)")
    parser.add_argument(
        "--noise",
        type=float,
        default=d.noise_sigma,
        help=f"sensor noise std, fraction of full scale (default {d.noise_sigma:g})",
    )
    parser.add_argument(
        "--motion-blur",
        type=float,
        default=d.motion_blur,
        help="shutter as a fraction of the frame interval (default 0 = off)",
    )
    parser.add_argument(
        "--low-texture",
        type=float,
        default=d.low_texture_fraction,
        help=f"fraction of low-texture surfaces (default {d.low_texture_fraction:g})",
    )
    parser.add_argument(
        "--texture-photos",
        nargs="+",
        default=[],
        metavar="DIR",
        help="folders (or files) of photographs used as surface textures",
    )
    parser.add_argument(
        "--photo-fraction",
        type=float,
        default=None,
        help="probability that a textured surface wears a photograph (default 0.7 with --texture-photos, else 0)",
    )
    parser.add_argument(
        "--scene-scale",
        type=float,
        default=d.scene_scale,
        help="scale depths and camera positions by this factor, images unchanged (0.25: a near-range scene; default 1)",
    )
    parser.add_argument(
        "--room-scale",
        type=float,
        default=d.room_scale,
        help="indoor: move the walls out from the camera's region by this factor, objects unmoved (default 1)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    parser.add_argument("--compress", action="store_true", help="zstd-compress the mcap chunks")
    parser.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> SyntheticConfig:
    """The validated :class:`SyntheticConfig` that ``args`` describe (DataError if invalid)."""
    config = SyntheticConfig(
        width=args.width,
        height=args.height,
        focal_px=args.focal,
        frames=args.frames,
        profile=args.profile,
        trajectory=args.trajectory,
        seed=args.seed,
        fps=args.fps,
        noise_sigma=args.noise,
        motion_blur=args.motion_blur,
        low_texture_fraction=args.low_texture,
        min_depth=args.min_depth,
        max_depth=args.max_depth,
        tracking_loss=default_tracking_loss(args.frames) if args.tracking_loss and args.frames > 0 else (),
        texture_photos=tuple(args.texture_photos),
        photo_fraction=(0.7 if args.texture_photos else 0.0) if args.photo_fraction is None else args.photo_fraction,
        scene_scale=args.scene_scale,
        room_scale=args.room_scale,
    )
    return config.validate()


def run(args: argparse.Namespace) -> int:
    """Render and write the bag; 0 on success. User errors raise DataError / BagError (exit 2)."""
    config = config_from_args(args)
    with tqdm(total=config.frames, unit="frame", disable=args.quiet, desc="synth") as bar:
        count = write_sequence_bag(
            args.out,
            generate_sequence(config),
            overwrite=args.overwrite,
            progress=bar.update,
            compress=args.compress,
        )
    if not args.quiet:
        lost = sum(length for _, length in config.tracking_loss)
        print(
            f"wrote {count} {config.width}x{config.height} frames ({config.profile.value}, "
            f"{config.trajectory.value}, seed {config.seed}, {lost} without pose) to {args.out}"
        )
    return 0
