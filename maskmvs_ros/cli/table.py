"""``maskmvs table``: one accuracy table (Markdown) from replay metrics JSON files."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from maskmvs_ros.errors import DataError

__all__ = ["register", "run", "table_rows"]

COLUMNS = ("l1_rel", "l1_inv", "sc_inv", "delta_1_25", "scale_ratio")
HEADER = "| run | method | planes | frames | L1-rel | L1-inv (1/m) | sc-inv | delta<1.25 | scale | oracle L1-rel |"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``table`` subcommand."""
    p = subparsers.add_parser("table", help="Markdown accuracy table from replay --metrics JSON files")
    p.add_argument("metrics", nargs="+", type=Path, help="metrics JSON files written by maskmvs replay --metrics")
    p.set_defaults(func=run)


def _cell(value: object) -> str:
    return f"{value:.3f}" if isinstance(value, (int, float)) else "-"


def table_rows(paths: list[Path]) -> list[str]:
    """Header, separator and one row per metrics JSON (the file stem names the run)."""
    rows = [HEADER, "|" + " --- |" * HEADER.count(" | ") + " --- |"]
    for path in paths:
        try:
            report = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise DataError(f"metrics {str(path)!r}: not a readable JSON report: {err}") from err
        if not isinstance(report, dict) or "frames_out" not in report:
            raise DataError(f"metrics {str(path)!r}: not a maskmvs replay report (no frames_out)")
        planes = (report.get("params") or {}).get("planes", "-")
        oracle = (report.get("oracle_median") or {}).get("l1_rel")
        frames = f"{report.get('frames_evaluated', 0)} / {report.get('frames_in', 0)}"
        cells = [
            path.stem,
            str(report.get("method", "-")),
            str(planes),
            frames,
            *(_cell(report.get(k)) for k in COLUMNS),
            _cell(oracle),
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def run(args: argparse.Namespace) -> int:
    """Print the table; 0 on success."""
    print("\n".join(table_rows(list(args.metrics))))
    return 0
