"""``maskmvs replay INPUT --out OUTPUT``: run a bag through the node's depth pipeline, offline.

INPUT is a rosbag2 folder (sqlite3 or mcap), a single .db3 / .mcap, or a
plain .mcap written outside ROS. OUTPUT is a new rosbag2 (mcap) bag with the
node's topics, ``depth/image_rect`` (32FC1 m, NaN invalid), ``depth/camera_info``,
``confidence/image_rect`` and ``confidence/camera_info``, under
``--output-namespace``, stamped like the input images.

The code path is the node's (ingest rules, message adapters, pose association, keyframe
buffer, estimator) with the node's parameters: ``--params`` (default: the
shipped config/maskmvs.yaml), then ``--set NAME=VALUE``, then ``--method``,
``--weights``, ``--device`` and ``--pose-type``. Every frame is processed
and the same input gives the same output bytes, unless ``--realtime``
emulates the live node's latest-frame-only dropping at the bag's rate.

With ``--gt-depth-topic`` the depth is evaluated against ground truth
(exact stamps): a table is printed, ``--metrics FILE`` writes JSON, and
``--preview DIR`` writes PNG strips, a contact sheet and an error-vs-depth
plot. Ctrl-C stops after the current frame, keeps what was done (exit 130).
The bag is built in ``OUT.partial``, which journals every inferred frame: a
killed replay (SIGKILL, power cut) is continued with ``--resume`` and gives
the same bytes as an uninterrupted run; without ``--resume`` a run refuses
the left-over folder (``--overwrite`` discards it).
A message that cannot be decoded is skipped and listed; an input that
cannot be read any further keeps every frame before that point (exit 2).
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path
from typing import Any, cast

import yaml
from tqdm import tqdm

from maskmvs_ros.errors import BagError, ConfigError
from maskmvs_ros.replay.harness import ReplayHarness, ReplayOptions, ReplayResult
from maskmvs_ros.replay.report import MetricsCollector, build_report, format_table, write_json
from maskmvs_ros.replay.resume import partial_dir
from maskmvs_ros.stream.params import (
    PARAMS,
    PARAMS_BY_NAME,
    RENAMED,
    DeprecatedParameterWarning,
    NodeParams,
    check_value,
    load_params_file,
    validate_params,
)

__all__ = [
    "register",
    "run",
    "default_params_path",
    "params_from_args",
    "add_param_arguments",
    "add_topic_arguments",
    "replay_options",
    "check_outputs",
    "replay",
    "DEFAULT_PREVIEW_MAX",
]

DEFAULT_PREVIEW_MAX = 24
_SHOW_BAD = 5  # undecodable messages named on stderr (the metrics JSON lists all)
_POSE_TYPES = PARAMS_BY_NAME["pose_type"].choices


def default_params_path() -> Path | None:
    """The shipped ``config/maskmvs.yaml``: installed share folder, then the source checkout."""
    candidates = [Path(sys.prefix) / "share" / "maskmvs_ros" / "config" / "maskmvs.yaml"]
    candidates += [
        Path(p) / "share" / "maskmvs_ros" / "config" / "maskmvs.yaml"
        for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
        if p
    ]
    candidates.append(Path(__file__).resolve().parents[2] / "config" / "maskmvs.yaml")
    return next((p for p in candidates if p.is_file()), None)


def _parse_set(text: str) -> tuple[str, Any]:
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ConfigError(f"--set expects NAME=VALUE, got {text!r}")
    if name in RENAMED:
        warnings.warn(
            f"--set {name}: deprecated; use {RENAMED[name]} (same value and unit; the old name will be removed)",
            DeprecatedParameterWarning,
            stacklevel=2,
        )
        name = RENAMED[name]
    if name not in PARAMS_BY_NAME:
        raise ConfigError(f"--set {name}: unknown parameter (known: {', '.join(p.name for p in PARAMS)})")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as err:
        raise ConfigError(f"--set {name}: cannot parse value {raw!r}: {err}") from None
    if isinstance(PARAMS_BY_NAME[name].default, str) and not isinstance(value, str):
        value = raw  # e.g. --set weights=123.safetensors stays a string
    return name, check_value(PARAMS_BY_NAME[name], value)


def add_param_arguments(parser: argparse.ArgumentParser) -> None:
    """``--params``, ``--set``, ``--method``, ``--weights``, ``--device`` (shared with demo)."""
    group = parser.add_argument_group("parameters (as maskmvs_node's)")
    group.add_argument(
        "--params", type=Path, default=None, help="ROS 2 parameters YAML (default: the shipped config/maskmvs.yaml)"
    )
    group.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set any node parameter (repeatable), e.g. --set min_confidence=0.3",
    )
    group.add_argument("--method", choices=PARAMS_BY_NAME["method"].choices, help="depth method")
    group.add_argument("--weights", help="safetensors weights path (method maskmvs)")
    group.add_argument("--device", help="auto | cpu | cuda | cuda:N")


def params_from_args(args: argparse.Namespace, **overrides: Any) -> tuple[NodeParams, Path | None]:
    """Params file, then ``--set``, then the dedicated flags, then ``overrides``; validated."""
    path = args.params if args.params is not None else default_params_path()
    if args.params is not None and not args.params.is_file():
        raise ConfigError(f"--params {str(args.params)!r} does not exist")
    base = load_params_file(path) if path is not None else validate_params({})
    values = dict(base.values)
    values.update(dict(_parse_set(s) for s in args.set))
    for name in ("method", "weights", "device", "pose_type"):
        if getattr(args, name, None) is not None:
            values[name] = getattr(args, name)
    values.update({k: v for k, v in overrides.items() if v is not None})
    return validate_params(values), path


def add_topic_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``topics`` group (input topics, pose source, GT, output namespace; shared with batch)."""
    d = ReplayOptions()
    topics = parser.add_argument_group("topics")
    topics.add_argument(
        "--image-topic",
        default=d.image_topic,
        help=f"sensor_msgs/Image or CompressedImage (JPEG, PNG); default {d.image_topic}",
    )
    topics.add_argument("--camera-info-topic", default=d.camera_info_topic, help=f"default {d.camera_info_topic}")
    topics.add_argument("--pose-topic", default=d.pose_topic, help=f"default {d.pose_topic}")
    topics.add_argument("--pose-type", choices=_POSE_TYPES, help="pose message layout (default: params, pose_stamped)")
    topics.add_argument(
        "--pose-from-tf",
        metavar="WORLD_FRAME",
        help="take camera poses from /tf and /tf_static (chain WORLD_FRAME -> image frame_id)",
    )
    topics.add_argument(
        "--gt-depth-topic", help="ground-truth depth (16UC1 mm, 32FC1 m or compressedDepth), exact stamps"
    )
    topics.add_argument("--output-namespace", default=d.output_namespace, help=f"default {d.output_namespace}")


def replay_options(args: argparse.Namespace, **changes: Any) -> ReplayOptions:
    """ReplayOptions from the topic arguments (and replay's output flags where ``args`` has them), then ``changes``."""
    values = dict(
        image_topic=args.image_topic,
        camera_info_topic=args.camera_info_topic,
        pose_topic=args.pose_topic,
        pose_from_tf=args.pose_from_tf,
        gt_depth_topic=args.gt_depth_topic,
        output_namespace=args.output_namespace,
        copy_inputs=getattr(args, "copy_inputs", False),
        realtime=getattr(args, "realtime", False),
        overwrite=getattr(args, "overwrite", False),
        resume=getattr(args, "resume", False),
    )
    return ReplayOptions(**{**values, **changes})


def register(subparsers: Any) -> None:
    """Add the ``replay`` subcommand to the ``maskmvs`` parser."""
    parser = subparsers.add_parser(
        "replay",
        help="run a bag through the depth pipeline into a new bag, with metrics and previews",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("input", type=Path, help="rosbag2 folder, .db3 or .mcap file")
    parser.add_argument("--out", type=Path, required=True, help="output bag folder to create")
    add_topic_arguments(parser)
    add_param_arguments(parser)
    out = parser.add_argument_group("output")
    out.add_argument("--copy-inputs", action="store_true", help="also copy the input topics into the output bag")
    out.add_argument(
        "--realtime", action="store_true", help="emulate the live node's dropping (latest frame only) at the bag's rate"
    )
    out.add_argument("--metrics", type=Path, help="write metrics JSON here (needs --gt-depth-topic for errors)")
    out.add_argument("--preview", type=Path, metavar="DIR", help="write PNG previews into DIR")
    out.add_argument(
        "--preview-every",
        type=int,
        default=0,
        help="keep every k-th published frame (default 0: an even spread of --preview-max)",
    )
    out.add_argument(
        "--preview-max",
        type=int,
        default=DEFAULT_PREVIEW_MAX,
        help=f"most frames in the preview (strips and contact sheet; default {DEFAULT_PREVIEW_MAX})",
    )
    out.add_argument("--gt-min-depth", type=float, default=0.5, help="evaluated GT range, m (default 0.5)")
    out.add_argument("--gt-max-depth", type=float, default=50.0, help="evaluated GT range, m (default 50)")
    out.add_argument(
        "--overwrite", action="store_true", help="replace existing outputs (and discard a killed replay's OUT.partial)"
    )
    out.add_argument(
        "--resume",
        action="store_true",
        help="continue the replay a kill left in OUT.partial (same bytes as one uninterrupted run)",
    )
    out.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    parser.set_defaults(func=run)


def check_outputs(
    input_path: Path, out: Path, metrics: Path | None, preview: Path | None, overwrite: bool, resume: bool = False
) -> None:
    """Refuse outputs that exist (without ``overwrite``) or that would replace the input.

    With ``resume``, an ``out`` that exists is a committed replay (finished, or ended with Ctrl-C) and holds
    nothing that says which settings made it: that is refused too, rather than taken as done.
    """
    src, dst = input_path.resolve(), out.resolve()
    if src == dst or dst in src.parents:
        raise BagError(f"--out {str(out)!r} would replace the input {str(input_path)!r}")
    if not overwrite:
        if resume and (out.exists() or out.is_symlink()) and not partial_dir(out).exists():
            raise BagError(
                f"--resume: output {str(out)!r} is a finished replay (no {str(partial_dir(out))!r} to continue), "
                "nothing to resume; pass --overwrite instead of --resume to replay it again, or a new --out"
            )
        if out.exists() or out.is_symlink():
            raise BagError(f"output {str(out)!r} exists; pass --overwrite to replace it")
        if metrics is not None and metrics.exists():
            raise ConfigError(f"--metrics {str(metrics)!r} exists; pass --overwrite to replace it")
        if preview is not None and preview.is_dir() and any(preview.iterdir()):
            raise ConfigError(f"--preview {str(preview)!r} is not empty; pass --overwrite to write into it")
    if preview is not None and preview.exists() and not preview.is_dir():
        raise ConfigError(f"--preview {str(preview)!r} is not a folder")


def replay(
    harness: ReplayHarness,
    input_path: Path,
    out: Path,
    *,
    metrics_path: Path | None = None,
    preview_dir: Path | None = None,
    preview_every: int = 0,
    preview_max: int = DEFAULT_PREVIEW_MAX,
    max_strips: int | None = None,
    gt_range: tuple[float, float] = (0.5, 50.0),
    quiet: bool = False,
    progress: Any = None,
) -> tuple[ReplayResult, dict[str, Any]]:
    """Run ``harness`` with metrics / preview collectors, write the JSON and PNGs; (result, report).

    ``progress`` replaces the tqdm frame bar (see :meth:`ReplayHarness.run`).
    """
    observers: list[Any] = []
    collector = MetricsCollector(*gt_range) if harness.options.gt_depth_topic else None
    if collector is not None:
        observers.append(collector)
    preview = None
    if preview_dir is not None:
        from maskmvs_ros.replay.preview import PreviewCollector

        preview = PreviewCollector(preview_every, preview_max)
        observers.append(preview)
    with tqdm(unit="frame", desc="replay", disable=quiet or progress is not None) as bar:
        result = harness.run(
            input_path, out, observers, handle_sigint=True, progress=bar if progress is None else progress
        )
    report = build_report(result, collector)
    if metrics_path is not None:
        write_json(report, metrics_path)
    if preview is not None:
        from maskmvs_ros.replay.preview import write_preview

        curve = collector.curve() if collector is not None else None
        write_preview(cast(Path, preview_dir), preview, curve, result.method, max_strips=max_strips)
    return result, report


def run(args: argparse.Namespace) -> int:
    """Replay; 0 on success, 130 when interrupted. User errors raise MaskMVSError (exit 2)."""
    params, params_path = params_from_args(args)
    if args.resume and args.overwrite:
        raise ConfigError("--resume and --overwrite exclude each other (--overwrite discards what --resume keeps)")
    check_outputs(args.input, args.out, args.metrics, args.preview, args.overwrite, args.resume)
    options = replay_options(args)
    if args.preview_every < 0:
        raise ConfigError(f"--preview-every must be >= 1 (0 = automatic), got {args.preview_every}")
    harness = ReplayHarness(params, options)
    result, report = replay(
        harness,
        args.input,
        args.out,
        metrics_path=args.metrics,
        preview_dir=args.preview,
        preview_every=args.preview_every,
        preview_max=args.preview_max,
        gt_range=(args.gt_min_depth, args.gt_max_depth),
        quiet=args.quiet,
    )
    if result.resumed:
        print(f"maskmvs replay: resumed: {result.resumed} frames came from the killed run's journal", file=sys.stderr)
    if not args.quiet:
        print(f"params: {params_path or 'built-in defaults'}; {result.description}")
        print(format_table(report))
        print(f"wrote {result.frames_out} depth frames to {args.out}")
    for bad in result.undecodable[:_SHOW_BAD]:
        print(
            f"maskmvs replay: skipped a message on {bad.topic} at log time {bad.log_time_ns} ns: {bad.reason}",
            file=sys.stderr,
        )
    if len(result.undecodable) > _SHOW_BAD:
        print(
            f"maskmvs replay: skipped {len(result.undecodable) - _SHOW_BAD} more undecodable messages "
            f"(all listed in --metrics)",
            file=sys.stderr,
        )
    if result.stopped is not None:
        print(
            f"maskmvs replay: error: {result.stopped}; kept {result.frames_out} depth frames of "
            f"{result.frames_in} input frames in {args.out}",
            file=sys.stderr,
        )
        return 2
    if result.interrupted:
        print(
            f"maskmvs replay: interrupted after {result.frames_in} input frames; kept {result.frames_out} depth "
            f"frames in {args.out} (marked interrupted)",
            file=sys.stderr,
        )
        return 130
    return 0
