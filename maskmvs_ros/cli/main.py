"""Entry point of the ``maskmvs`` command.

Each subcommand lives in its own module under :mod:`maskmvs_ros.cli` and
exposes ``register(subparsers)``, which adds its parser and sets
``func=run`` where ``run(args) -> int``. A user error (any
:class:`~maskmvs_ros.errors.MaskMVSError`) prints one clear line and exits 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from maskmvs_ros.errors import DeprecatedParameterWarning, MaskMVSError
from maskmvs_ros.stream.worker import tune_malloc

__all__ = ["main", "main_exit", "build_parser", "SUBCOMMANDS"]

SUBCOMMANDS: tuple[str, ...] = (
    "demo",
    "synth",
    "convert",
    "replay",
    "batch",
    "planes",
    "train",
    "bench",
    "table",
)


class _Parser(argparse.ArgumentParser):
    """argparse parser whose usage errors exit 2 with one line (argparse's default)."""


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every available subcommand."""
    parser = _Parser(prog="maskmvs", description="MaskMVS multi-view depth for ROS 2.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"maskmvs_ros.cli.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"maskmvs_ros.cli.{name}":
                raise
            continue
        module.register(subparsers)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
    """A renamed parameter is one line on stderr; other warnings print as Python prints them."""
    if issubclass(category, DeprecatedParameterWarning):
        print(f"maskmvs: warning: {message}", file=sys.stderr)
    else:
        _PYTHON_SHOWWARNING(message, category, filename, lineno, file, line)


_PYTHON_SHOWWARNING = warnings.showwarning


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``maskmvs`` with ``argv`` (default ``sys.argv[1:]``); return the exit code.

    malloc is tuned as in the node (:func:`~maskmvs_ros.stream.worker.tune_malloc`) for every command but
    ``bench``: its same-run baseline is the code before issue 13, which ran on glibc's default allocator
    (tuned, the baseline's float64 warp stops page-faulting: 112-116 against 129-130 ms per 128x160 frame),
    and glibc cannot switch back within a process. The bench's current-code rows are thus conservative.
    """
    warnings.showwarning = _show_warning
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command != "bench":
        tune_malloc()
    try:
        return int(args.func(args))
    except MaskMVSError as err:
        print(f"maskmvs {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"maskmvs {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())


def main_exit() -> None:
    """Console-script wrapper: ``sys.exit(main())``."""
    sys.exit(main())
