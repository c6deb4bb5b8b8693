"""``maskmvs batch INPUT... --out DIR``: replay many bags on Ray, on this machine or a cluster.

INPUT: rosbag2 folders, .mcap or .db3 files, or folders that contain them
(searched recursively; a folder with metadata.yaml is one bag). Every bag
goes through the code ``maskmvs replay`` runs, with the same parameters
(``--params``, ``--set``, ``--method``, ``--weights``, ``--device``, the
topic flags), so ``DIR/<name>/`` holds the bytes ``maskmvs replay BAG --out
X/<name>`` writes. Per bag: ``DIR/<name>/`` (the depth bag),
``DIR/<name>.metrics.json`` (with ``--gt-depth-topic``) and
``DIR/<name>.preview/`` (with ``--preview``); ``<name>`` is the bag's
folder or file name, prefixed with its parent folders where two bags share
one. ``DIR/summary.json`` and ``DIR/summary.csv`` hold one row per bag
(status, frames in / out, drops, time, metrics), rewritten as bags finish.

Without ``--address`` a local Ray instance (bound to 127.0.0.1, no
dashboard) runs ``--workers`` workers of ``--threads-per-worker`` threads
and is shut down afterwards; ``--address auto`` or ``ray://HOST:PORT`` uses
a running cluster (every node needs this package and the same paths). Each
worker loads the model once. A failing bag is recorded and the others go
on; a bag whose worker dies is retried once on another worker. ``--resume``
skips the bags an earlier run of the same settings finished. Exit code 0:
every bag ok; 1: some failed; 2: bad arguments; 130: Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import collections
import csv
import enum
import io
import json
import os
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from maskmvs_ros.atomic import atomic_output
from maskmvs_ros.cli.replay import (
    DEFAULT_PREVIEW_MAX,
    add_param_arguments,
    add_topic_arguments,
    params_from_args,
    replay_options,
)
from maskmvs_ros.core.metrics import METRIC_KEYS
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.replay.harness import ReplayHarness, ReplayOptions
from maskmvs_ros.stream.params import NodeParams
from maskmvs_ros.stream.pipeline import DropReason

__all__ = [
    "register",
    "run",
    "discover_bags",
    "unique_names",
    "format_summary",
    "local_ray_environment",
    "BagStatus",
    "BagTask",
    "ROW_FIELDS",
    "BAG_SUFFIXES",
    "SUMMARY_JSON",
    "SUMMARY_CSV",
]

BAG_SUFFIXES = (".mcap", ".db3")
SUMMARY_JSON, SUMMARY_CSV = "summary.json", "summary.csv"
_ADDRESS = re.compile(r"^(auto|ray://[^\s:/]+:\d+|[^\s:/]+:\d+)$")
ROW_FIELDS: tuple[str, ...] = (
    "name",
    "status",
    "attempts",
    "frames_in",
    "frames_out",
    "dropped",
    "wall_s",
    "frames_per_s",
    "frames_evaluated",
    *METRIC_KEYS,
    *(f"dropped_{r.value}" for r in DropReason),
    "worker",
    "input",
    "output",
    "metrics",
    "preview",
    "error",
)
"""Columns of a summary row (summary.csv); summary.json rows also hold ``drops`` and ``bad_messages`` dicts."""


class BagStatus(enum.Enum):
    """What became of one bag in a batch."""

    OK = "ok"
    FAILED = "failed"
    INTERRUPTED = "interrupted"  # its replay saw Ctrl-C; the bag was kept, marked interrupted
    SKIPPED = "skipped"  # complete from an earlier run (--resume); the row is that run's
    PENDING = "pending"  # not finished (yet)


@dataclass(frozen=True)
class BagTask:
    """One bag of a batch and its outputs (paths as the workers see them: shared storage on a cluster)."""

    name: str
    input: Path
    output: Path
    metrics: Path | None = None
    preview: Path | None = None
    preview_max: int = DEFAULT_PREVIEW_MAX

    @property
    def outputs(self) -> list[Path]:
        """The bag folder, metrics JSON and preview folder that this task writes."""
        return [p for p in (self.output, self.metrics, self.preview) if p is not None]

    def row(self, status: BagStatus, **fields: Any) -> dict[str, Any]:
        """A summary row with every :data:`ROW_FIELDS` key (None where unknown)."""
        row: dict[str, Any] = dict.fromkeys(ROW_FIELDS)
        row.update(
            name=self.name,
            status=status.value,
            attempts=0,
            input=str(self.input),
            output=str(self.output),
            metrics=str(self.metrics) if self.metrics else None,
            preview=str(self.preview) if self.preview else None,
            drops={},
            bad_messages={},
        )
        row.update(fields)
        return row


def local_ray_environment() -> None:
    """Environment of a local Ray instance that stays on localhost; set before ``ray`` is imported."""
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # node address 127.0.0.1: every server binds to it
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"


def register(subparsers: Any) -> None:
    """Add the ``batch`` subcommand to the ``maskmvs`` parser."""
    parser = subparsers.add_parser(
        "batch",
        help="replay many bags (a fleet's recordings) on Ray, locally or on a cluster",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "inputs",
        type=Path,
        nargs="+",
        metavar="INPUT",
        help="rosbag2 folder, .mcap / .db3 file, or a folder containing them",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder (one bag per input, and the summary)")
    engine = parser.add_argument_group("engine (Ray)")
    engine.add_argument("--address", help="Ray cluster: auto | HOST:PORT | ray://HOST:PORT (default: a local instance)")
    engine.add_argument("--workers", type=int, help="workers (default: CPUs // --threads-per-worker)")
    engine.add_argument(
        "--threads-per-worker",
        type=int,
        help="torch CPU threads per worker (default: the threads parameter, or 1 if it is 0)",
    )
    add_topic_arguments(parser)
    add_param_arguments(parser)
    out = parser.add_argument_group("output")
    out.add_argument("--preview", action="store_true", help="write PNG previews into DIR/<name>.preview/")
    out.add_argument(
        "--preview-max",
        type=int,
        default=DEFAULT_PREVIEW_MAX,
        help=f"most frames per preview (default {DEFAULT_PREVIEW_MAX})",
    )
    out.add_argument("--resume", action="store_true", help="skip the bags an earlier run finished")
    out.add_argument("--overwrite", action="store_true", help="redo every bag, replacing earlier outputs")
    out.add_argument("--quiet", action="store_true", help="no progress bars, no table")
    parser.set_defaults(func=run)


# -- inputs ---------------------------------------------------------------------------


def _excluded(path: Path, out: Path) -> bool:
    resolved = path.resolve()
    return resolved == out or out in resolved.parents or path.name.startswith(".") or ".partial" in path.name


def discover_bags(inputs: Sequence[Path], out: Path) -> list[Path]:
    """Every bag in ``inputs``, in order (folders searched recursively, sorted); nothing under ``out``."""
    out = out.resolve()
    found: list[Path] = []
    for path in inputs:
        if not path.exists():
            raise ConfigError(f"input {str(path)!r} does not exist")
        if path.is_file():
            if path.suffix not in BAG_SUFFIXES:
                raise ConfigError(
                    f"input {str(path)!r} is not a bag: expected a rosbag2 folder, a .mcap or .db3 "
                    "file, or a folder containing them"
                )
            found.append(path)
        elif (path / "metadata.yaml").is_file():
            found.append(path)
        else:
            inside = []
            for folder, dirs, files in os.walk(path):
                here = Path(folder)
                dirs[:] = sorted(d for d in dirs if not _excluded(here / d, out))
                inside += [here / d for d in dirs if (here / d / "metadata.yaml").is_file()]
                dirs[:] = [d for d in dirs if not (here / d / "metadata.yaml").is_file()]
                inside += sorted(
                    here / f for f in files if Path(f).suffix in BAG_SUFFIXES and not _excluded(here / f, out)
                )
            if not inside:
                raise ConfigError(
                    f"input {str(path)!r}: no bags in it (rosbag2 folders, .mcap or .db3 files, searched recursively)"
                )
            found += sorted(inside)
    seen: set[Path] = set()
    unique = []
    for p in found:
        if p.resolve() not in seen:
            seen.add(p.resolve())
            unique.append(p)
    return unique


def unique_names(bags: Sequence[Path]) -> list[str]:
    """Output names: the folder name or file stem of each bag, unique.

    Parent folders are prefixed (``robot1_day``) where two bags share a name, then ``-2``, ``-3`` where even
    the whole paths do.
    """
    chains = []
    for bag in bags:
        resolved = bag.resolve()
        leaf = resolved.stem if resolved.suffix in BAG_SUFFIXES and not resolved.is_dir() else resolved.name
        chains.append([leaf] + [p.name for p in resolved.parents])
    depth = [1] * len(bags)
    while True:
        names = ["_".join(reversed(c[:d])) for c, d in zip(chains, depth)]
        deeper = [
            i
            for i, n in enumerate(names)
            if depth[i] < len(chains[i])
            and chains[i][depth[i]]
            and any(names[j] == n and chains[j] != chains[i] for j in range(len(names)))
        ]  # parents can tell them apart
        if not deeper:
            break
        for i in deeper:
            depth[i] += 1
    seen: collections.Counter[str] = collections.Counter()
    out = []
    for name in names:
        seen[name] += 1
        out.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return out


# -- outputs and resume ------------------------------------------------------------------


def _settings(params: NodeParams, options: ReplayOptions, preview: bool, preview_max: int) -> dict[str, Any]:
    """What decides a bag's outputs; --resume needs the earlier run's to match."""
    options_dict = {k: v for k, v in asdict(options).items() if k not in ("overwrite", "resume")}
    settings = {"params": params.values, "options": options_dict, "preview": preview, "preview_max": preview_max}
    return json.loads(json.dumps(settings))


def _load_summary(out: Path) -> dict[str, Any] | None:
    path = out / SUMMARY_JSON
    if not path.exists():
        return None
    try:
        summary = json.loads(path.read_text())
        if not isinstance(summary, dict) or not isinstance(summary.get("bags"), list):
            raise ValueError("no 'bags' list")
    except (OSError, ValueError) as err:
        raise ConfigError(f"{str(path)!r}: not a batch summary ({err}); remove it or pass --overwrite") from None
    return summary


def _complete(task: BagTask, row: dict[str, Any] | None) -> bool:
    """The earlier run finished ``task``: its row says ok and every output is there."""
    if row is None or row.get("status") not in (BagStatus.OK.value, BagStatus.SKIPPED.value):
        return False
    if Path(str(row.get("input"))).resolve() != task.input.resolve():
        return False
    return (task.output / "metadata.yaml").is_file() and all(p.exists() for p in task.outputs)


def _diff(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> str | None:
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            found = _diff(va, vb, f"{prefix}{key}.")
            if found:
                return found
        elif va != vb:
            return f"{prefix}{key} was {va!r}, now {vb!r}"
    return None


def _write_summary(out: Path, summary: dict[str, Any]) -> None:
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    with atomic_output(out / SUMMARY_JSON) as tmp:
        tmp.write_text(text)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=ROW_FIELDS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in summary["bags"])
    with atomic_output(out / SUMMARY_CSV) as tmp:
        tmp.write_text(buffer.getvalue())


def _clean(value: Any) -> Any:
    """NaN (a metric of a bag without evaluated frames) as null, as in the metrics JSON."""
    if isinstance(value, float) and value != value:
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    return value


def _totals(rows: list[dict[str, Any]], wall_s: float) -> dict[str, Any]:
    """Counts over the finished bags (this run's and skipped ones); rates over this run's bags and wall time."""
    statuses = collections.Counter(r["status"] for r in rows)
    done = [r for r in rows if r["status"] in (BagStatus.OK.value, BagStatus.SKIPPED.value)]
    ran = [r for r in rows if r["status"] == BagStatus.OK.value]
    frames_ran = sum(r["frames_in"] or 0 for r in ran)
    return {
        "bags": len(rows),
        **{s.value: statuses.get(s.value, 0) for s in BagStatus},
        "frames_in": sum(r["frames_in"] or 0 for r in done),
        "frames_out": sum(r["frames_out"] or 0 for r in done),
        "dropped": sum(r["dropped"] or 0 for r in done),
        "wall_s": wall_s,
        "bags_per_min": 60.0 * len(ran) / wall_s if wall_s > 0 else None,
        "frames_per_s": frames_ran / wall_s if wall_s > 0 else None,
    }


def format_summary(summary: dict[str, Any]) -> str:
    """The printed table: one line per bag, then the totals."""
    rows, t = summary["bags"], summary["totals"]
    width = max([len(r["name"]) for r in rows] + [4])
    gt = any(r.get("l1_rel") is not None for r in rows)
    head = f"{'bag':<{width}}  {'status':<11} {'frames in/out':>13} {'dropped':>7} {'time s':>7} {'frames/s':>8}"
    lines = [head + (f" {'L1-rel':>7}" if gt else "") + "  error"]
    for r in rows:
        frames = f"{r['frames_in']}/{r['frames_out']}" if r["frames_in"] is not None else "-"
        cells = [
            f"{r['name']:<{width}}",
            f"{r['status']:<11}",
            f"{frames:>13}",
            f"{r['dropped'] if r['dropped'] is not None else '-':>7}",
            f"{r['wall_s']:7.1f}" if r["wall_s"] is not None else f"{'-':>7}",
            f"{r['frames_per_s']:8.2f}" if r["frames_per_s"] is not None else f"{'-':>8}",
        ]
        if gt:
            cells.append(f"{r['l1_rel']:7.3f}" if r.get("l1_rel") is not None else f"{'-':>7}")
        error = (r.get("error") or "")[:160]
        lines.append("  ".join(cells[:2]) + " " + " ".join(cells[2:]) + (f"  {error}" if error else ""))
    rate = (
        f"{t['bags_per_min']:.2f} bags/min, {t['frames_per_s']:.2f} frames/s" if t["bags_per_min"] is not None else "-"
    )
    workers, threads = summary["workers"], summary["threads_per_worker"]
    lines.append(
        f"total: {t['bags']} bags ({t['ok']} ok, {t['skipped']} skipped, {t['failed']} failed"
        + (f", {t['interrupted']} interrupted" if t["interrupted"] else "")
        + (f", {t['pending']} not done" if t["pending"] else "")
        + f"); {t['frames_in']} frames in, {t['frames_out']} out, {t['dropped']} dropped; this run "
        f"{t['wall_s']:.1f} s with Ray start-up on {workers} worker{'s' * (workers != 1)} x {threads} "
        f"thread{'s' * (threads != 1)} ({rate})"
    )
    return "\n".join(lines)


# -- the command ---------------------------------------------------------------------


def _check_args(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.threads_per_worker is not None and args.threads_per_worker < 1:
        raise ConfigError(f"--threads-per-worker must be >= 1, got {args.threads_per_worker}")
    if args.preview_max < 1:
        raise ConfigError(f"--preview-max must be >= 1, got {args.preview_max}")
    if args.resume and args.overwrite:
        raise ConfigError("--resume and --overwrite exclude each other (resume keeps finished bags)")
    if args.address is not None and not _ADDRESS.match(args.address):
        raise ConfigError(f"--address must be auto, HOST:PORT or ray://HOST:PORT, got {args.address!r}")
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {str(args.out)!r} exists and is not a folder")


def run(args: argparse.Namespace) -> int:
    """Batch replay; 0 all ok, 1 some failed, 130 on Ctrl-C. User errors raise MaskMVSError (exit 2)."""
    _check_args(args)
    params, params_path = params_from_args(args)
    threads = args.threads_per_worker or params.values["threads"] or 1
    params = params.replace(threads=threads)
    # Every bag's outputs were checked here first; a retried bag starts over (its partial is removed).
    options = replay_options(args, overwrite=True, resume=False)
    ReplayHarness(params, options)  # refuses clashing topics now, not in every worker
    weights = params.values["weights"]
    if params.values["method"] == "maskmvs" and weights and not Path(weights).is_file():
        raise ConfigError(f"--weights {weights!r} does not exist")
    bags = discover_bags(args.inputs, args.out)
    for bag in bags:
        if bag.is_dir() and bag.resolve() in (args.out.resolve(), *args.out.resolve().parents):
            raise ConfigError(f"--out {str(args.out)!r} is inside the input bag {str(bag)!r}")
    gt, out = args.gt_depth_topic is not None, args.out.absolute()  # absolute: workers may start elsewhere
    tasks = [
        BagTask(
            name,
            bag.absolute(),
            out / name,
            out / f"{name}.metrics.json" if gt else None,
            out / f"{name}.preview" if args.preview else None,
            args.preview_max,
        )
        for bag, name in zip(bags, unique_names(bags))
    ]
    settings = _settings(params, options, args.preview, args.preview_max)
    return _run_tasks(args, tasks, params, options, settings, params_path)


def _run_tasks(
    args: argparse.Namespace,
    tasks: list[BagTask],
    params: NodeParams,
    options: ReplayOptions,
    settings: dict[str, Any],
    params_path: Path | None,
) -> int:
    out: Path = args.out
    earlier = _load_summary(out) if out.is_dir() else None
    rows: dict[str, dict[str, Any]] = {}
    if args.resume and earlier is not None:
        change = _diff(earlier.get("settings", {}), settings)
        if change:
            raise ConfigError(
                f"--resume: the settings differ from the earlier run in {str(out)!r} ({change}); "
                "pass --overwrite to redo every bag"
            )
        before = {r.get("name"): r for r in earlier["bags"] if isinstance(r, dict)}
        rows = {
            t.name: {**before[t.name], "status": BagStatus.SKIPPED.value}
            for t in tasks
            if _complete(t, before.get(t.name))
        }
    elif not args.resume and not args.overwrite:
        existing = [p for t in tasks for p in t.outputs if p.exists()]
        if earlier is not None or existing:
            what = SUMMARY_JSON if earlier is not None else str(existing[0])
            raise ConfigError(
                f"--out {str(out)!r} holds an earlier batch ({what}); pass --resume to skip the "
                "finished bags or --overwrite to redo them"
            )
    todo = [t for t in tasks if t.name not in rows]
    rows.update({t.name: t.row(BagStatus.PENDING) for t in todo})
    if args.address is None:
        local_ray_environment()
    from maskmvs_ros.cli.batch_engine import EngineConfig, run_batch  # imports ray: after the environment is set

    gpu = params.values["device"].startswith("cuda")
    config = EngineConfig(args.address, args.workers, params.values["threads"], gpu, args.quiet)
    summary: dict[str, Any] = {
        "settings": settings,
        "params_file": str(params_path) if params_path else None,
        "address": args.address or "local",
        "workers": 0,
        "threads_per_worker": config.threads,
        "interrupted": False,
    }
    start = time.perf_counter()

    def save(row: dict[str, Any] | None = None) -> None:
        if row is not None:
            rows[row["name"]] = _clean(row)
        ordered = [rows[t.name] for t in tasks]
        summary.update(bags=ordered, totals=_totals(ordered, time.perf_counter() - start))
        out.mkdir(parents=True, exist_ok=True)
        _write_summary(out, summary)

    def started(workers: int) -> None:
        summary["workers"] = workers
        save()

    interrupted = False
    if todo:
        try:
            run_batch(todo, params, options, config, started, save)
        except KeyboardInterrupt:
            interrupted = summary["interrupted"] = True
    save()
    if not args.quiet:
        print(format_summary(summary))
    if interrupted:
        t = summary["totals"]
        print(
            f"maskmvs batch: interrupted; {t['ok'] + t['skipped']} of {t['bags']} bags done, kept in "
            f"{out} (--resume continues)",
            file=sys.stderr,
        )
        return 130
    done = (BagStatus.OK.value, BagStatus.SKIPPED.value)
    return 0 if all(r["status"] in done for r in summary["bags"]) else 1
