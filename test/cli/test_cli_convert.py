"""``maskmvs convert``: exit code 0 on success, 2 with one clear line on bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from maskmvs_ros.bag import open_bag
from maskmvs_ros.cli.main import main


def _generic_folder(root: Path, n: int = 3) -> Path:
    (root / "rgb").mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(str(root / "rgb" / f"{i}.png"), np.full((4, 5, 3), i, np.uint8))
    (root / "poses.txt").write_text("".join(f"{i} 0 0 {i} 0 0 0 1\n" for i in range(n)))
    (root / "K.txt").write_text("10 10 2 1.5\n")
    return root


def test_convert_prints_summary_and_returns_0(tmp_path: Path, capsys) -> None:
    src = _generic_folder(tmp_path / "src")
    assert main(["convert", "generic", str(src), "--out", str(tmp_path / "bag")]) == 0
    captured = capsys.readouterr()
    assert f"wrote 3 frames from {src} to {tmp_path / 'bag'}" in captured.out
    assert "3/3" in captured.err  # the tqdm bar
    with open_bag(tmp_path / "bag") as bag:
        assert "/camera/depth_gt" not in bag.topics()  # no depth in the source
        assert bag.message_counts()["/camera/image_raw"] == 3


def test_quiet_prints_nothing(tmp_path: Path, capsys) -> None:
    src = _generic_folder(tmp_path / "src")
    assert main(["convert", "generic", str(src), "--out", str(tmp_path / "bag"), "--quiet"]) == 0
    assert capsys.readouterr() == ("", "")


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--frames", "1:2:0"], "frames step must not be 0, got '1:2:0'"),
        (["--frames", "a:b"], "frames must hold integers"),
        (["--frames", "5:9"], "--frames '5:9' selects no frames"),
        (["--intrinsics", "1,2"], "intrinsics must be 'fx,fy,cx,cy'"),
        (["--size", "big"], "--size must be HxW in px"),
    ],
)
def test_bad_options_exit_2_with_one_line(tmp_path: Path, capsys, extra: list[str], needle: str) -> None:
    src = _generic_folder(tmp_path / "src")
    out = tmp_path / "bag"
    assert main(["convert", "generic", str(src), "--out", str(out), "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("maskmvs convert: error: ")
    assert needle in err
    assert not out.exists()


def test_existing_output_exits_2_unless_overwrite(tmp_path: Path, capsys) -> None:
    src = _generic_folder(tmp_path / "src")
    out = tmp_path / "bag"
    args = ["convert", "generic", str(src), "--out", str(out), "--quiet"]
    assert main(args) == 0
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"output '{out}' exists" in err and "--overwrite" in err
    assert main([*args, "--overwrite"]) == 0


def test_module_entry_point_bad_input_exits_2_with_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    absent = tmp_path / "absent"
    command = [sys.executable, "-m", "maskmvs_ros", "convert", "generic", str(absent)]
    command += ["--out", str(tmp_path / "bag")]
    bad = subprocess.run(command, env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.splitlines() == [
        f"maskmvs convert: error: generic folder '{absent}' does not exist or is not a directory"
    ]
    assert not (tmp_path / "bag").exists()
