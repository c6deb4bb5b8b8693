"""``maskmvs demo``: synthetic bag -> replay -> bag, metrics.json and previews; method choice;
an existing non-empty --out is refused unless --overwrite.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from maskmvs_ros.bag import open_bag
from maskmvs_ros.cli.demo import choose_method
from maskmvs_ros.cli.main import main
from maskmvs_ros.core.model import default_weights_path

SMALL = [
    "--frames",
    "8",
    "--width",
    "80",
    "--height",
    "64",
    "--fps",
    "10",
    "--network-height",
    "32",
    "--network-width",
    "40",
    "--set",
    "threads=1",
    "--set",
    "num_planes=12",
    "--strips",
    "1",
]


def _demo(out: Path, *extra: str) -> int:
    return main(["demo", "--out", str(out), *SMALL, *extra])


def test_demo_writes_bags_metrics_and_preview(tmp_path, capsys) -> None:
    out = tmp_path / "demo"
    assert _demo(out, "--quiet", "--method", "planesweep") == 0
    captured = capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["input", "metrics.json", "output", "preview"]
    report = json.loads((out / "metrics.json").read_text())
    assert report["method"] == "planesweep" and report["frames_in"] == 8
    assert report["frames_evaluated"] == report["frames_out"] > 0 and report["l1_rel"] is not None
    assert report["oracle_median"]["l1_rel"] is not None
    with open_bag(out / "input") as bag:
        assert bag.message_counts()["/camera/depth_gt"] == 8
    with open_bag(out / "output") as bag:
        assert bag.message_counts()["/camera/depth/image_rect"] == report["frames_out"]
    pngs = sorted(p.name for p in (out / "preview").iterdir())
    assert "contact_sheet.png" in pngs and "error_vs_depth.png" in pngs
    assert len([p for p in pngs if p.startswith("frame_")]) == 1
    assert "method planesweep" in captured.out and "oracle median" in captured.out
    assert "network 40x32" in captured.out and "ms per depth frame" in captured.out


def test_existing_non_empty_out_is_refused_unless_overwrite(tmp_path, capsys) -> None:
    out = tmp_path / "demo"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert _demo(out, "--quiet") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not empty; pass --overwrite" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert _demo(out, "--quiet", "--overwrite") == 0
    assert _demo(out, "--quiet", "--overwrite") == 0  # again, over its own outputs
    assert (out / "notes.txt").read_text() == "mine"  # only the demo's own outputs are replaced
    assert (out / "preview" / "contact_sheet.png").is_file()


def test_method_choice_says_why(tmp_path) -> None:
    assert choose_method("planesweep", None) == ("planesweep", "method planesweep (--method)")
    method, why = choose_method(None, str(tmp_path / "absent.safetensors"))
    assert method == "planesweep" and "no trained weights ship yet" in why and "absent.safetensors" in why
    weights = tmp_path / "w.safetensors"
    weights.write_bytes(b"x")
    assert choose_method(None, str(weights)) == ("maskmvs", f"method maskmvs with weights {weights}")


@pytest.mark.skipif(default_weights_path().is_file(), reason="weights ship: maskmvs runs")
def test_default_run_says_it_uses_planesweep_and_maskmvs_needs_weights(tmp_path, capsys) -> None:
    assert _demo(tmp_path / "a") == 0
    out = capsys.readouterr().out
    assert "no trained weights ship yet" in out and "using the classical planesweep method" in out
    assert _demo(tmp_path / "b", "--quiet", "--method", "maskmvs") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "weights" in err[0] and "does not exist" in err[0]
    assert not (tmp_path / "b").exists()  # refused before anything was written
