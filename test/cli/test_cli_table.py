"""``maskmvs table``: a Markdown accuracy table from real replay reports."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from maskmvs_ros.cli.main import main


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A replay report of a small synthetic bag (planesweep: no weights needed)."""
    root = tmp_path_factory.mktemp("table")
    bag = root / "bag"
    assert main(["synth", "--out", str(bag), "--frames", "8", "--width", "96", "--height", "72", "--quiet"]) == 0
    metrics = root / "room.json"
    assert (
        main(
            [
                "replay",
                str(bag),
                "--out",
                str(root / "out"),
                "--method",
                "planesweep",
                "--quiet",
                "--set",
                "network_height=72",
                "--set",
                "network_width=96",
                "--set",
                "min_baseline_m=0.02",
                "--gt-depth-topic",
                "/camera/depth_gt",
                "--metrics",
                str(metrics),
            ]
        )
        == 0
    )
    return metrics


def test_table_has_one_row_per_report_with_its_numbers(report: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["table", str(report), str(report)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and lines[0].startswith("| run | method |")
    assert lines[1].count("---") == lines[0].count("|") - 1
    data = json.loads(report.read_text())
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[:3] == ["room", "planesweep", "auto"]
    assert cells[3] == f"{data['frames_evaluated']} / {data['frames_in']}"
    assert float(cells[4]) == pytest.approx(data["l1_rel"], abs=5e-4)
    assert float(cells[-1]) == pytest.approx(data["oracle_median"]["l1_rel"], abs=5e-4)


def test_a_file_that_is_not_a_report_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"hello": 1}')
    assert main(["table", str(bad)]) == 2
    assert "bad.json" in capsys.readouterr().err
    bad.write_text("{")
    assert main(["table", str(bad)]) == 2
