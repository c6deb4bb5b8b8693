"""``maskmvs demo``: the main job end to end, on a synthetic indoor sequence.

Renders a synthetic indoor sequence with exact depth, writes it as a
rosbag2 (mcap) bag, and replays it through the node's depth pipeline with
the shipped weights, or with the classical ``planesweep`` method while no
weights ship (it says which). Into ``--out`` (default ``./maskmvs-demo``) it
writes ``input/`` (the synthetic bag), ``output/`` (the node's depth and
confidence topics with their camera_infos), ``metrics.json`` and ``preview/`` (contact sheet,
error-vs-depth plot and a few frame strips), then prints the metrics table
with the oracle-median reference row. An existing non-empty ``--out`` is
refused unless ``--overwrite`` (which replaces only these outputs).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from maskmvs_ros.bag import SequenceTopics, write_sequence_bag
from maskmvs_ros.cli.replay import DEFAULT_PREVIEW_MAX, add_param_arguments, params_from_args, replay
from maskmvs_ros.core.model import default_weights_path
from maskmvs_ros.data.synthetic.scene import DepthProfile
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.data.synthetic.trajectories import TrajectoryKind
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.replay.harness import ReplayHarness, ReplayOptions
from maskmvs_ros.replay.report import format_table

__all__ = ["register", "run", "choose_method", "DEMO_OUTPUTS"]

DEMO_OUTPUTS = ("input", "output", "metrics.json", "preview")
"""What the demo writes into ``--out`` (and what ``--overwrite`` replaces)."""


def register(subparsers: Any) -> None:
    """Add the ``demo`` subcommand to the ``maskmvs`` parser."""
    parser = subparsers.add_parser(
        "demo",
        help="synthetic sequence -> bag -> depth replay, with metrics and previews",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=Path("maskmvs-demo"), help="output folder (default ./maskmvs-demo)")
    parser.add_argument("--overwrite", action="store_true", help="replace the demo outputs in an existing --out")
    parser.add_argument("--frames", type=int, default=40, help="synthetic frames (default 40)")
    parser.add_argument("--width", type=int, default=320, help="image width, px (default 320)")
    parser.add_argument("--height", type=int, default=240, help="image height, px (default 240)")
    parser.add_argument("--fps", type=float, default=5.0, help="synthetic frame rate, Hz (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="scene and trajectory seed (default 0)")
    parser.add_argument(
        "--network-height",
        type=int,
        default=None,
        help="network height, px (default: the weights' / 120 for planesweep)",
    )
    parser.add_argument(
        "--network-width", type=int, default=None, help="network width, px (default: the weights' / 160 for planesweep)"
    )
    parser.add_argument("--strips", type=int, default=4, help="per-frame preview strips (default 4)")
    parser.add_argument("--quiet", action="store_true", help="only the summary table")
    add_param_arguments(parser)
    parser.set_defaults(func=run)


def choose_method(requested: str | None, weights: str | None) -> tuple[str, str]:
    """The method to run and a sentence saying why."""
    if requested:
        return requested, f"method {requested} (--method)"
    path = Path(weights) if weights else default_weights_path()
    if path.is_file():
        return "maskmvs", f"method maskmvs with weights {path}"
    return "planesweep", f"no trained weights ship yet ({path} is absent): using the classical planesweep method"


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ConfigError(f"--out {str(out)!r} exists and is not empty; pass --overwrite or choose another --out")


def run(args: argparse.Namespace) -> int:
    """Run the demo; 0 on success, 130 when interrupted. User errors raise MaskMVSError (exit 2)."""
    t0 = time.perf_counter()
    out: Path = args.out
    _check_out(out, args.overwrite)
    method, why = choose_method(args.method, args.weights)
    if method == "planesweep":
        net_h, net_w = args.network_height or 120, args.network_width or 160
    else:
        net_h, net_w = args.network_height, args.network_width
    args.method = method
    params, _ = params_from_args(args, network_height=net_h, network_width=net_w)
    config = SyntheticConfig(
        width=args.width,
        height=args.height,
        frames=args.frames,
        fps=args.fps,
        seed=args.seed,
        profile=DepthProfile.INDOOR,
        trajectory=TrajectoryKind.HANDHELD,
    ).validate()
    log = (lambda *a: None) if args.quiet else print
    log(f"maskmvs demo: {why}")
    topics = SequenceTopics()
    harness = ReplayHarness(
        params,
        ReplayOptions(
            image_topic=topics.image,
            camera_info_topic=topics.camera_info,
            pose_topic=topics.pose,
            gt_depth_topic=topics.depth,
            overwrite=args.overwrite,
        ),
    )
    _ = harness.pipeline  # load the method (and weights) before rendering: a WeightsError comes first
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=config.frames, unit="frame", desc="render", disable=args.quiet, leave=False) as bar:
        write_sequence_bag(out / "input", generate_sequence(config), overwrite=args.overwrite, progress=bar.update)
    t_synth = time.perf_counter() - t0
    preview = out / "preview"
    if args.overwrite and preview.is_dir():
        shutil.rmtree(preview)
    min_depth, max_depth = config.depth_range
    result, report = replay(
        harness,
        out / "input",
        out / "output",
        metrics_path=out / "metrics.json",
        preview_dir=preview,
        preview_every=0,
        preview_max=DEFAULT_PREVIEW_MAX,
        max_strips=max(args.strips, 0),
        gt_range=(max(min_depth, 0.1), max_depth),
        quiet=args.quiet,
    )
    total = time.perf_counter() - t0
    print(
        f"maskmvs demo: {config.frames} synthetic {config.width}x{config.height} indoor frames, "
        f"{why.split(':')[-1].strip() if method == 'planesweep' else why}; network "
        f"{result.network_hw[1]}x{result.network_hw[0]}"
    )
    print(format_table(report))
    mean_ms = 1000 * sum(result.inference_s) / max(len(result.inference_s), 1)
    print(f"time: {total:.1f} s total ({t_synth:.1f} s rendering, {mean_ms:.0f} ms per depth frame)")
    print(f"wrote {out / 'output'} (bag), {out / 'metrics.json'}, {preview / 'contact_sheet.png'}")
    if result.interrupted:
        print(f"maskmvs demo: interrupted; kept {result.frames_out} depth frames in {out / 'output'}", file=sys.stderr)
        return 130
    return 0
