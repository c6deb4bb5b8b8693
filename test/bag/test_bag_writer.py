"""BagWriter / write_sequence_bag: round trip through rosbags and mcap, QoS, determinism,
atomic output, refusal to clobber, Ctrl-C keeps what was written.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from maskmvs_ros.bag import INTERRUPTED_KEY, BagQos, BagWriter, open_bag, write_sequence_bag
from maskmvs_ros.errors import BagError, DataError
from maskmvs_ros.msgs.camera_info import camera_info_to_intrinsics
from maskmvs_ros.msgs.image import image_to_depth, image_to_rgb
from maskmvs_ros.msgs.pose import pose_to_matrix

TOPICS = {
    "/camera/image_raw": "sensor_msgs/msg/Image",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/pose": "geometry_msgs/msg/PoseStamped",
    "/camera/depth_gt": "sensor_msgs/msg/Image",
}


def _check_decoded(topic: str, msg, frame) -> None:
    """The decoded message of ``topic`` holds exactly the frame's data."""
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == frame.stamp_ns
    if topic == "/camera/image_raw":
        assert msg.encoding == "rgb8" and msg.header.frame_id == "camera_optical_frame"
        np.testing.assert_array_equal(image_to_rgb(msg), frame.image_hw3)
    elif topic == "/camera/depth_gt":
        assert msg.encoding == "32FC1"
        np.testing.assert_array_equal(image_to_depth(msg), frame.depth_hw)  # NaN == NaN here
    elif topic == "/camera/camera_info":
        intrinsics = camera_info_to_intrinsics(msg)
        np.testing.assert_array_equal(intrinsics.K_33, frame.K_33)
        assert intrinsics.size_hw == frame.image_hw3.shape[:2]
    else:
        assert msg.header.frame_id == "world"
        np.testing.assert_allclose(pose_to_matrix(msg), frame.world_T_cam, atol=1e-12)


def test_round_trip_with_rosbags_reader(tmp_path: Path, frames) -> None:
    out = tmp_path / "seq"
    assert write_sequence_bag(out, frames) == 4
    typestore = get_typestore(Stores.ROS2_JAZZY)
    by_stamp = {f.stamp_ns: f for f in frames}
    seen: dict[str, list[int]] = {t: [] for t in TOPICS}
    with Reader(out) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for connection, log_time, raw in reader.messages():
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            _check_decoded(connection.topic, msg, by_stamp[log_time])
            seen[connection.topic].append(log_time)
    stamps = [f.stamp_ns for f in frames]
    assert seen["/camera/image_raw"] == stamps
    assert seen["/camera/camera_info"] == stamps
    assert seen["/camera/depth_gt"] == stamps
    assert seen["/camera/pose"] == [s for i, s in enumerate(stamps) if i != 2]  # NaN pose skipped


def test_round_trip_with_mcap_library(tmp_path: Path, frames) -> None:
    out = tmp_path / "seq"
    write_sequence_bag(out, frames)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    by_stamp = {f.stamp_ns: f for f in frames}
    counts: dict[str, int] = {}
    with (out / "seq.mcap").open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        channels = summary.channels.values()
        assert {c.topic: summary.schemas[c.schema_id].name for c in channels} == TOPICS
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert message.log_time == message.publish_time
            msg = typestore.deserialize_cdr(message.data, schema.name)
            _check_decoded(channel.topic, msg, by_stamp[message.log_time])
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {
        "/camera/image_raw": 4,
        "/camera/camera_info": 4,
        "/camera/pose": 3,
        "/camera/depth_gt": 4,
    }


def test_offered_qos_is_recorded_like_ros2_bag_record(tmp_path: Path, frames) -> None:
    out = tmp_path / "seq"
    write_sequence_bag(out, frames)
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["seq.mcap"]
    assert meta["message_count"] == 15
    assert meta["starting_time"]["nanoseconds_since_epoch"] == frames[0].stamp_ns
    infinite = {"sec": 9223372036, "nsec": 854775807}
    for entry in meta["topics_with_message_count"]:
        (qos,) = entry["topic_metadata"]["offered_qos_profiles"]
        assert (qos["reliability"], qos["durability"], qos["history"]) == (
            "reliable",
            "volatile",
            "keep_last",
        )
        assert qos["depth"] == 10 and qos["deadline"] == infinite
        assert entry["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    with (out / "seq.mcap").open("rb") as stream:
        for channel in make_reader(stream).get_summary().channels.values():
            (qos,) = yaml.safe_load(channel.metadata["offered_qos_profiles"])
            assert qos["reliability"] == "reliable" and qos["liveliness"] == "automatic"


def test_same_frames_give_identical_bytes(tmp_path: Path, frame_factory) -> None:
    for compress in (False, True):
        a, b = tmp_path / f"a{compress}" / "bag", tmp_path / f"b{compress}" / "bag"
        write_sequence_bag(a, frame_factory(), compress=compress)
        write_sequence_bag(b, frame_factory(), compress=compress)
        assert sorted(p.name for p in a.iterdir()) == ["bag.mcap", "metadata.yaml"]
        for name in ("bag.mcap", "metadata.yaml"):
            assert (a / name).read_bytes() == (b / name).read_bytes(), (name, compress)
    compressed, plain = (tmp_path / f"a{c}/bag/bag.mcap" for c in (True, False))
    assert compressed.stat().st_size < plain.stat().st_size


def test_existing_output_is_refused_unless_overwrite(tmp_path: Path, frame_factory) -> None:
    out = tmp_path / "seq"
    write_sequence_bag(out, frame_factory(4))
    with pytest.raises(BagError, match="exists.*overwrite"):
        write_sequence_bag(out, frame_factory(2))
    with open_bag(out) as bag:
        assert bag.message_counts()["/camera/image_raw"] == 4
    assert write_sequence_bag(out, frame_factory(2), overwrite=True) == 2
    with open_bag(out) as bag:
        assert bag.message_counts()["/camera/image_raw"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_exception_leaves_no_output(tmp_path: Path, frame_factory) -> None:
    def failing():
        yield from frame_factory(2)
        raise RuntimeError("camera unplugged")

    with pytest.raises(RuntimeError, match="camera unplugged"):
        write_sequence_bag(tmp_path / "seq", failing())
    assert list(tmp_path.iterdir()) == []


def test_bad_frame_is_a_data_error_and_leaves_no_output(tmp_path: Path, frame_factory) -> None:
    frames = frame_factory(2)
    bad = dataclasses.replace(frames[1], image_hw3=frames[1].image_hw3.astype(np.float32))
    with pytest.raises(DataError, match="frame 1.*image_hw3 must be uint8"):
        write_sequence_bag(tmp_path / "seq", [frames[0], bad])
    assert list(tmp_path.iterdir()) == []


def test_keyboard_interrupt_keeps_frames_written_so_far(tmp_path: Path, frame_factory) -> None:
    def interrupted():
        yield from frame_factory(3, nan_pose_index=None)
        raise KeyboardInterrupt

    out = tmp_path / "seq"
    with pytest.raises(KeyboardInterrupt):
        write_sequence_bag(out, interrupted())
    with open_bag(out) as bag:
        assert bag.message_counts() == dict.fromkeys(TOPICS, 3)
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"] == {INTERRUPTED_KEY: "true"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_writer_refuses_unknown_topic_and_unserialisable_message(tmp_path: Path) -> None:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    String = typestore.types["std_msgs/msg/String"]
    with BagWriter(tmp_path / "b", typestore=typestore) as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String", qos=BagQos.LATCHED)
        with pytest.raises(BagError, match="'/other' was not added.*'/chatter'"):
            bag.write("/other", 1, String(data="x"))
        with pytest.raises(BagError, match="cannot serialise a std_msgs/msg/String"):
            bag.write("/chatter", 1, object())
        with pytest.raises(BagError, match="no/such/Type"):
            bag.add_topic("/x", "no/such/Type")
        bag.write("/chatter", 5, String(data="hello"))
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    (topic,) = meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    (qos,) = topic["topic_metadata"]["offered_qos_profiles"]
    assert qos["durability"] == "transient_local" and qos["depth"] == 1
    with open_bag(tmp_path / "b") as bag:
        assert [(m.log_time_ns, m.msg.data) for m in bag.messages()] == [(5, "hello")]
