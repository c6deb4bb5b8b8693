"""``maskmvs replay``: outputs, parameter precedence, exit 2 with one line (and nothing lost) on
every kind of bad input, exit 130 on Ctrl-C.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from maskmvs_ros.bag import INTERRUPTED_KEY, open_bag, write_sequence_bag
from maskmvs_ros.cli.main import main
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.stream.pipeline import DepthPipeline
from maskmvs_ros.types import SequenceFrame

TS = get_typestore(Stores.ROS2_JAZZY)
FAST = [
    "--method",
    "planesweep",
    "--set",
    "network_height=32",
    "--set",
    "network_width=40",
    "--set",
    "threads=1",
    "--set",
    "num_planes=12",
    "--set",
    "min_baseline_m=0.05",
    "--device",
    "cpu",
]


@pytest.fixture(scope="module")
def frames() -> list[SequenceFrame]:
    cfg = SyntheticConfig(width=80, height=64, frames=8, seed=3, trajectory="sideways", low_texture_fraction=0.0)
    return list(generate_sequence(cfg))


@pytest.fixture(scope="module")
def bag(tmp_path_factory, frames) -> Path:
    path = tmp_path_factory.mktemp("cli") / "seq"
    write_sequence_bag(path, frames)
    return path


def _replay(bag: Path, out: Path, *extra: str) -> int:
    return main(["replay", str(bag), "--out", str(out), *FAST, *extra])


def test_replay_writes_bag_metrics_and_preview(bag, tmp_path, capsys) -> None:
    out, metrics, preview = tmp_path / "out", tmp_path / "m.json", tmp_path / "prev"
    rc = _replay(
        bag,
        out,
        "--gt-depth-topic",
        "/camera/depth_gt",
        "--metrics",
        str(metrics),
        "--preview",
        str(preview),
        "--preview-max",
        "2",
        "--set",
        "min_confidence=0.25",
    )
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    report = json.loads(metrics.read_text())
    assert report["method"] == "planesweep" and report["params"]["min_confidence"] == 0.25
    assert report["frames_in"] == 8 and 0 < report["frames_evaluated"] == report["frames_out"]
    with open_bag(out) as result:
        assert result.message_counts()["/camera/depth/image_rect"] == report["frames_out"]
    pngs = sorted(p.name for p in preview.iterdir())
    assert "contact_sheet.png" in pngs and "error_vs_depth.png" in pngs
    assert len([p for p in pngs if p.startswith("frame_")]) == 2
    assert "oracle median" in captured.out and "method=planesweep" in captured.out
    assert f"wrote {report['frames_out']} depth frames to {out}" in captured.out
    assert "8/8" in captured.err  # the tqdm bar


def test_quiet_without_gt_prints_nothing(bag, tmp_path, capsys) -> None:
    assert _replay(bag, tmp_path / "out", "--quiet") == 0
    assert capsys.readouterr() == ("", "")


def test_flags_override_the_params_file(bag, tmp_path) -> None:
    params = tmp_path / "p.yaml"
    params.write_text(
        yaml.safe_dump({"/**": {"ros__parameters": {"method": "maskmvs", "min_confidence": 0.5, "num_neighbours": 1}}})
    )
    metrics = tmp_path / "m.json"
    assert _replay(bag, tmp_path / "out", "--params", str(params), "--metrics", str(metrics), "--quiet") == 0
    values = json.loads(metrics.read_text())["params"]
    assert values["method"] == "planesweep"  # --method beats the file
    assert values["min_confidence"] == 0.5 and values["num_neighbours"] == 1  # the file beats the defaults
    assert values["network_height"] == 32  # --set beats the file and the defaults


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("maskmvs replay: error: "), err
    return err[0]


def _bag_with(path: Path, frames, *, drop_topic: str | None = None, empty_topic: str | None = None) -> Path:
    """A sqlite3 sequence bag, with one topic left out or declared without messages."""
    from maskmvs_ros.msgs.camera_info import camera_info_from_K
    from maskmvs_ros.msgs.flavours import make_header, rosbags_types
    from maskmvs_ros.msgs.image import image_from_numpy
    from maskmvs_ros.msgs.pose import pose_stamped_from_matrix

    types = rosbags_types(TS)
    topics = {
        "/camera/image_raw": "sensor_msgs/msg/Image",
        "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
        "/camera/pose": "geometry_msgs/msg/PoseStamped",
    }
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {t: writer.add_connection(t, m, typestore=TS) for t, m in topics.items() if t != drop_topic}
        for f in frames:
            header = make_header(f.stamp_ns, "cam", types)
            msgs = {
                "/camera/image_raw": image_from_numpy(f.image_hw3, "rgb8", header, types),
                "/camera/camera_info": camera_info_from_K(f.K_33, 80, 64, header, types),
                "/camera/pose": pose_stamped_from_matrix(f.world_T_cam, make_header(f.stamp_ns, "w", types), types),
            }
            for topic, msg in msgs.items():
                if topic in conns and topic != empty_topic:
                    writer.write(conns[topic], f.stamp_ns, TS.serialize_cdr(msg, topics[topic]))
    return path


def _truncated(path: Path, bag: Path) -> Path:
    data = (bag / "seq.mcap").read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _corrupt_db3(path: Path, frames) -> Path:
    db3 = _bag_with(path / "sq", frames) / "sq.db3"
    data = db3.read_bytes()
    db3.write_bytes(data[: int(len(data) * 0.4)])
    return path / "sq"


@pytest.mark.parametrize(
    "case, needle",
    [
        ("missing", "does not exist"),
        ("text-file", "is not a bag"),
        ("folder-without-metadata", "no metadata.yaml"),
        ("truncated-mcap", "corrupt or truncated"),
        ("corrupt-db3", "corrupt or truncated"),
        (
            "topic-absent",
            "has no topic '/nope' (expected type sensor_msgs/msg/CompressedImage or sensor_msgs/msg/Image); "
            "it has: /camera/camera_info (",
        ),
        ("wrong-type", "has type 'sensor_msgs/msg/Image', expected 'sensor_msgs/msg/CameraInfo'"),
        ("pose-type-mismatch", "has type 'geometry_msgs/msg/PoseStamped', expected 'nav_msgs/msg/Odometry'"),
        ("no-camera-info-topic", "has no topic '/camera/camera_info'"),
        ("camera-info-empty", "camera_info topic '/camera/camera_info' has no messages"),
        ("no-poses", "pose topic '/camera/pose' has no messages: no poses (--pose-type pose_stamped"),
    ],
)
def test_bad_input_exits_2_with_one_line(case, needle, bag, frames, tmp_path, capsys) -> None:
    src, extra = tmp_path / "in", []
    if case == "text-file":
        src = tmp_path / "notes.txt"
        src.write_text("hello")
    elif case == "folder-without-metadata":
        src.mkdir()
        (src / "x.db3").write_bytes(b"")
    elif case == "truncated-mcap":
        src = _truncated(tmp_path / "cut.mcap", bag)
    elif case == "corrupt-db3":
        src = _corrupt_db3(tmp_path, frames)
    elif case in ("topic-absent", "wrong-type", "pose-type-mismatch"):
        src = bag
        extra = {
            "topic-absent": ["--image-topic", "/nope"],
            "wrong-type": ["--camera-info-topic", "/camera/depth_gt"],
            "pose-type-mismatch": ["--pose-type", "odometry"],
        }[case]
    elif case == "no-camera-info-topic":
        _bag_with(src, frames, drop_topic="/camera/camera_info")
    elif case == "camera-info-empty":
        _bag_with(src, frames, empty_topic="/camera/camera_info")
    elif case == "no-poses":
        _bag_with(src, frames, empty_topic="/camera/pose")
    out = tmp_path / "out"
    assert _replay(src, out, "--quiet", *extra) == 2
    line = _one_error_line(capsys)
    assert needle in line, line
    assert not out.exists() and not list(tmp_path.glob("out.partial-*"))


def test_existing_outputs_are_refused_unless_overwrite(bag, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert _replay(bag, out, "--quiet") == 2
    assert "exists; pass --overwrite" in _one_error_line(capsys)
    assert (out / "keep.txt").read_text() == "mine"
    metrics = tmp_path / "m.json"
    metrics.write_text("{}")
    assert _replay(bag, tmp_path / "other", "--metrics", str(metrics), "--quiet") == 2
    assert "--metrics" in _one_error_line(capsys) and metrics.read_text() == "{}"
    assert _replay(bag, out, "--quiet", "--overwrite") == 0
    with open_bag(out) as result:
        assert result.message_counts()["/camera/depth/image_rect"] > 0


def test_output_may_not_replace_the_input(bag, tmp_path, capsys) -> None:
    assert _replay(bag, bag, "--quiet", "--overwrite") == 2
    assert "would replace the input" in _one_error_line(capsys)
    assert (bag / "metadata.yaml").is_file()


def test_bad_parameters_exit_2(bag, tmp_path, capsys) -> None:
    for extra, needle in (
        (["--set", "colour=red"], "--set colour: unknown parameter"),
        (["--set", "min_confidence=high"], "parameter min_confidence: expected a number"),
        (["--set", "min_confidence"], "--set expects NAME=VALUE"),
        (["--params", str(tmp_path / "nope.yaml")], "does not exist"),
    ):
        assert _replay(bag, tmp_path / "out", "--quiet", *extra) == 2
        assert needle in _one_error_line(capsys)


def test_ctrl_c_exits_130_and_keeps_the_output(bag, tmp_path, capsys, monkeypatch) -> None:
    real_run, calls = DepthPipeline.run, []

    def run_then_interrupt(self, job):  # the real inference; Ctrl-C arrives during the 2nd one
        calls.append(job.ref.stamp_ns)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return real_run(self, job)

    monkeypatch.setattr(DepthPipeline, "run", run_then_interrupt)
    out, metrics = tmp_path / "out", tmp_path / "m.json"
    rc = _replay(bag, out, "--quiet", "--gt-depth-topic", "/camera/depth_gt", "--metrics", str(metrics))
    assert rc == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("maskmvs replay: interrupted after") and "kept 2 depth" in err[0]
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"] == {INTERRUPTED_KEY: "true"}
    report = json.loads(metrics.read_text())
    assert report["interrupted"] is True and report["frames_out"] == 2 and report["frames_in"] < 8
    with open_bag(out) as result:
        depth = [m.msg for m in result.messages(["/camera/depth/image_rect"])]
    assert [d.header.stamp.sec * 10**9 + d.header.stamp.nanosec for d in depth] == calls
    assert all(np.isfinite(np.frombuffer(d.data, np.float32)).any() for d in depth)


def test_copy_inputs_realtime_and_namespace_flags(bag, tmp_path) -> None:
    out = tmp_path / "out"
    assert _replay(bag, out, "--quiet", "--copy-inputs", "--realtime", "--output-namespace", "/depth_cam") == 0
    with open_bag(out) as result:
        topics, counts = result.topics(), result.message_counts()
    assert {"/camera/image_raw", "/camera/camera_info", "/camera/pose"} <= set(topics)
    assert (
        counts["/camera/image_raw"] == 8
        and counts["/depth_cam/depth/image_rect"] == counts["/depth_cam/confidence/image_rect"] > 0
    )
    assert "/camera/depth_gt" not in topics  # only the topics the replay read are copied
