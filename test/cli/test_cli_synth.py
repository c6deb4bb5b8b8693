"""``maskmvs synth``: writes a readable rosbag2 (mcap); bad parameters exit 2 with one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from maskmvs_ros.cli.main import main
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.msgs.image import image_to_depth, image_to_rgb
from maskmvs_ros.msgs.pose import pose_to_matrix

TOPICS = {
    "/camera/image_raw": "sensor_msgs/msg/Image",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/pose": "geometry_msgs/msg/PoseStamped",
    "/camera/depth_gt": "sensor_msgs/msg/Image",
}


def _read(bag: Path) -> dict[str, list]:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list] = {}
    with Reader(bag) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(typestore.deserialize_cdr(raw, connection.msgtype))
    return out


def test_synth_writes_a_bag_with_five_small_frames(tmp_path: Path) -> None:
    bag = tmp_path / "synth"
    args = [
        "synth",
        "--out",
        str(bag),
        "--frames",
        "5",
        "--width",
        "64",
        "--height",
        "48",
        "--seed",
        "3",
        "--trajectory",
        "sideways",
        "--quiet",
    ]
    assert main(args) == 0
    messages = _read(bag)
    assert {t: len(m) for t, m in messages.items()} == {t: 5 for t in TOPICS}
    expected = list(generate_sequence(SyntheticConfig(width=64, height=48, frames=5, seed=3, trajectory="sideways")))
    for msg, frame in zip(messages["/camera/image_raw"], expected, strict=True):
        assert (msg.width, msg.height, msg.encoding) == (64, 48, "rgb8")
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == frame.stamp_ns
        np.testing.assert_array_equal(image_to_rgb(msg), frame.image_hw3)
    for msg, frame in zip(messages["/camera/depth_gt"], expected, strict=True):
        np.testing.assert_array_equal(image_to_depth(msg), frame.depth_hw)
    for msg, frame in zip(messages["/camera/pose"], expected, strict=True):
        np.testing.assert_allclose(pose_to_matrix(msg), frame.world_T_cam, atol=1e-9)
    info = messages["/camera/camera_info"][0]
    assert info.k[0] == pytest.approx(0.9 * 64) and info.k[2] == pytest.approx(31.5)
    # the bag exists now: without --overwrite it is refused, with it replaced
    assert main(args) == 2
    assert main([*args, "--overwrite", "--focal", "40"]) == 0
    assert _read(bag)["/camera/camera_info"][0].k[0] == pytest.approx(40.0)


def test_synth_tracking_loss_and_outdoor(tmp_path: Path) -> None:
    bag = tmp_path / "lost"
    args = [
        "synth",
        "--out",
        str(bag),
        "--frames",
        "10",
        "--width",
        "32",
        "--height",
        "24",
        "--profile",
        "outdoor",
        "--trajectory",
        "forward",
        "--tracking-loss",
        "--quiet",
    ]
    assert main(args) == 0
    messages = _read(bag)
    assert len(messages["/camera/image_raw"]) == 10
    assert len(messages["/camera/depth_gt"]) == 10
    assert 0 < len(messages["/camera/pose"]) < 10  # lost frames carry no pose message
    depth = np.stack([image_to_depth(m) for m in messages["/camera/depth_gt"]])
    assert np.isnan(depth).any() and np.nanmax(depth) > 10.0  # sky and far structure


def test_synth_room_scale_renders_the_generator_s_far_walls(tmp_path: Path) -> None:
    """``--room-scale`` gives the bag the depth of ``SyntheticConfig(room_scale=...)``."""
    bag = tmp_path / "far"
    flags = ["--frames", "3", "--width", "40", "--height", "30", "--seed", "1000", "--room-scale", "1.6"]
    assert main(["synth", "--out", str(bag), "--quiet", *flags]) == 0
    depth = np.stack([image_to_depth(m) for m in _read(bag)["/camera/depth_gt"]])
    config = SyntheticConfig(frames=3, width=40, height=30, seed=1000, room_scale=1.6)
    want = np.stack([f.depth_hw for f in generate_sequence(config)])
    plain = np.stack([f.depth_hw for f in generate_sequence(SyntheticConfig(frames=3, width=40, height=30, seed=1000))])
    np.testing.assert_array_equal(depth, want)
    assert depth.max() > plain.max()


@pytest.mark.parametrize(
    "flags,words",
    [
        (["--frames", "0"], ["frames", "0"]),
        (["--focal", "-5"], ["focal", "-5"]),
        (["--min-depth", "3", "--max-depth", "2"], ["min_depth", "3.0", "max_depth=2.0"]),
        (["--profile", "mars"], ["profile", "mars"]),
        (["--trajectory", "spiral"], ["trajectory", "spiral"]),
        (["--room-scale", "0.5"], ["room_scale", "0.5"]),
        (["--room-scale", "1.5", "--profile", "outdoor"], ["room_scale", "indoor"]),
    ],
)
def test_bad_parameters_exit_2_with_one_clear_line(tmp_path: Path, capsys, flags, words) -> None:
    bag = tmp_path / "bad"
    assert main(["synth", "--out", str(bag), "--quiet", *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("maskmvs synth: error:")
    for word in words:
        assert word in err[0]
    assert not bag.exists()
