"""``maskmvs bench``: timings, FLOPs and the ratio to a matmul peak measured in the same run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from maskmvs_ros.cli.main import main


def test_bench_writes_ratios_measured_in_one_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    args = ["bench", "--width", "0.1", "--size", "64x80", "--neighbours", "2", "--repeats", "1",
            "--device", "cpu", "--json", str(out)]
    assert main(args) == 0
    result = json.loads(out.read_text())
    peak = result["matmul_peak_gflops"]
    (row,) = result["rows"]
    assert peak > 0 and row["gflop"] > 0
    assert row["peak_ratio"] == pytest.approx(row["gflops_per_s"] / peak)
    assert row["total_ms"] == pytest.approx(row["warp_ms"] + row["masknet_ms"] + row["dispnet_ms"])
    assert row["hz"] == pytest.approx(1000.0 / row["total_ms"])
    msgs = result["messages"]
    assert msgs["rgb8_640x480_to_numpy_ms"] > 0 and msgs["depth_640x480_to_32FC1_msg_ms"] > 0
    assert "GFLOP/s" in capsys.readouterr().out
    assert main(args) == 2  # an existing --json is not clobbered


def test_bench_cuda_without_cuda_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--device", "cuda", "--width", "0.1", "--size", "32x32"]) == 2
    assert "CUDA" in capsys.readouterr().err
