"""``maskmvs bench``: end-to-end timings through the node's pipeline, the same-run baseline and the roofline."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from maskmvs_ros.cli.main import main


def test_bench_end_to_end_with_baseline_and_roofline(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    args = [
        "bench",
        "--width",
        "0.1",
        "--size",
        "48x64",
        "--camera",
        "120x160",
        "--frames",
        "2",
        "--warmup",
        "3",
        "--repeats",
        "1",
        "--peak-n",
        "256",
        "--device",
        "cpu",
        "--precision",
        "fp32",
        "--json",
        str(out),
    ]
    assert main(args) == 0
    result = json.loads(out.read_text())
    peaks = result["peaks_gflops"]
    assert peaks["fp32"] > 0 and peaks["bf16"] > 0
    (prof,) = result["profiles"]
    assert prof["network_hw"] == [48, 64] and prof["camera_hw"] == [120, 160] and prof["neighbours"] == 2
    assert prof["frames"] == 2
    run, base = prof["run"], prof["baseline"]
    assert run["precision"] == "fp32" and base["precision"] == "fp32"
    # thread mode auto on a CPU: neighbour tasks (with the concurrent sweep timed); the baseline: torch's ops
    assert run["threads"].endswith("x neighbours") and base["threads"].endswith("x ops")
    assert set(run["stages_ms"]) == {"upload", "warp", "masknet", "dispnet", "sweep", "fusion", "scale"}
    # the default fusion_frames and scale_fit
    assert set(base["stages_ms"]) == {"upload", "warp", "masknet", "dispnet", "fusion", "scale"}
    for t in (run, base):
        assert all(v > 0 for v in t["stages_ms"].values())
        assert t["end_to_end_ms"] >= t["estimate_ms"] > 0 and t["decode_ms"] > 0 and t["output_ms"] > 0
    assert prof["speedup"] == pytest.approx(base["end_to_end_ms"] / run["end_to_end_ms"])
    assert prof["hz"] == pytest.approx(1000.0 / run["end_to_end_ms"])
    st = run["stages_ms"]
    assert prof["warp_share"] == pytest.approx(st["warp"] / (st["upload"] + st["warp"] + st["masknet"] + st["dispnet"]))
    assert prof["gflop_per_frame"] > 0
    assert prof["achieved_gflops"] == pytest.approx(prof["gflop_per_frame"] / ((st["sweep"] + st["dispnet"]) / 1e3))
    assert result["messages"]["depth_640x480_to_32FC1_msg_ms"] > 0
    text = capsys.readouterr().out
    assert "speedup over the baseline" in text and "of the bf16 peak" in text and "of the fp32 peak" in text
    assert main(args) == 2  # an existing --json is not clobbered


def test_bench_test_time_flip_runs_each_size_with_and_without_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--test-time-flip``: a second profile per size with the mirrored pass, and their ratio from one run."""
    out = tmp_path / "bench.json"
    args = ["bench", "--width", "0.1", "--size", "48x64", "--camera", "120x160", "--frames", "2", "--warmup", "3"]
    args += ["--repeats", "1", "--peak-n", "128", "--device", "cpu", "--precision", "fp32", "--no-baseline"]
    assert main([*args, "--no-messages", "--test-time-flip", "--json", str(out)]) == 0
    plain, flipped = json.loads(out.read_text())["profiles"]
    assert plain["name"] == "48x64" and flipped["name"] == "48x64 test_time_flip"
    assert plain["baseline"] is None and flipped["frames"] == 2
    ratio = flipped["run"]["end_to_end_ms"] / plain["run"]["end_to_end_ms"]
    assert f"test_time_flip at 48x64: {ratio:.2f}x the end-to-end time without it" in capsys.readouterr().out


def test_bench_user_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--device", "cuda", "--width", "0.1", "--size", "32x32"]) == 2
    assert "CUDA" in capsys.readouterr().err
    assert (
        main(
            [
                "bench",
                "--device",
                "cpu",
                "--precision",
                "fp16",
                "--width",
                "0.1",
                "--size",
                "32x32",
                "--no-baseline",
                "--frames",
                "1",
            ]
        )
        == 2
    )
    assert "fp16 needs a CUDA device" in capsys.readouterr().err
    assert main(["bench", "--warmup", "1"]) == 2
    assert "--warmup" in capsys.readouterr().err


def test_bench_node_overhead_from_the_nodes_diagnostics(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--node`` plays the frames to a real maskmvs_node over localhost DDS and reads its /diagnostics."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", "93")
    out = tmp_path / "bench.json"
    args = ["bench", "--width", "0.1", "--size", "48x64", "--camera", "120x160", "--frames", "2", "--warmup", "3"]
    args += ["--repeats", "1", "--peak-n", "128", "--device", "cpu", "--no-baseline", "--no-messages"]
    args += ["--node", "--node-rate", "5", "--node-seconds", "6", "--json", str(out)]
    assert main(args) == 0
    node = json.loads(out.read_text())["node"]
    assert node["frames_in"] >= 20 and 0 < node["frames_out"] <= node["frames_in"]
    assert node["output_latency_ms"] >= node["inference_ms"] > 0
    assert node["overhead_ms"] == pytest.approx(node["output_latency_ms"] - node["inference_ms"])
    assert node["overhead_share"] == pytest.approx(node["overhead_ms"] / node["inference_ms"])
    assert "% of inference" in capsys.readouterr().out


def test_a_share_above_a_peak_says_it_is_no_ceiling() -> None:
    from maskmvs_ros.cli.bench import _peak_share

    assert _peak_share(51.0, "fp32", 75.0) == "0.68 of the fp32 peak (75)"
    assert _peak_share(51.0, "bf16", 0.27) == (
        "188.89 of the bf16 peak (0.27) (above it: the networks did not run in this precision)"
    )
