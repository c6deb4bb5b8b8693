"""open_bag: rosbag2 mcap and sqlite3 bags, single storage files, plain mcap files,
topic / type checks, and a clear BagError for every kind of bad input.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from maskmvs_ros.bag import open_bag, write_sequence_bag
from maskmvs_ros.errors import BagError
from maskmvs_ros.msgs.image import image_to_rgb

TS = get_typestore(Stores.ROS2_JAZZY)
IMAGE, STRING = "sensor_msgs/msg/Image", "std_msgs/msg/String"


def _image(value: int, stamp_s: int):
    T, H, Img = (TS.types[k] for k in ("builtin_interfaces/msg/Time", "std_msgs/msg/Header", IMAGE))
    return Img(
        header=H(stamp=T(sec=stamp_s, nanosec=0), frame_id="cam"),
        height=2,
        width=3,
        encoding="rgb8",
        is_bigendian=0,
        step=9,
        data=np.full(18, value, np.uint8),
    )


def _string(text: str):
    return TS.types[STRING](data=text)


@pytest.fixture
def sequence_bag(tmp_path: Path, frames) -> Path:
    out = tmp_path / "seq"
    write_sequence_bag(out, frames)
    return out


def test_reads_sequence_bag_folder_and_its_mcap_file(sequence_bag: Path, frames) -> None:
    for path in (sequence_bag, sequence_bag / "seq.mcap"):
        with open_bag(path) as bag:
            assert bag.topics()["/camera/pose"] == "geometry_msgs/msg/PoseStamped"
            assert bag.message_counts()["/camera/pose"] == 3
            msgs = list(bag.messages(["/camera/image_raw", "/camera/pose"]))
        assert [m.log_time_ns for m in msgs] == sorted(m.log_time_ns for m in msgs)
        images = [m for m in msgs if m.topic == "/camera/image_raw"]
        assert [m.log_time_ns for m in images] == [f.stamp_ns for f in frames]
        for message, frame in zip(images, frames):
            assert message.msgtype == IMAGE
            np.testing.assert_array_equal(image_to_rgb(message.msg), frame.image_hw3)


def test_reads_sqlite3_bag_folder_and_db3_file(tmp_path: Path) -> None:
    out = tmp_path / "sq"
    with Writer(out, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        images = writer.add_connection("/img", IMAGE, typestore=TS)
        chat = writer.add_connection("/chat", STRING, typestore=TS)
        for i in (2, 0, 1):  # written out of order: read back in log-time order
            writer.write(images, i * 10**9, TS.serialize_cdr(_image(10 * i, i), IMAGE))
        writer.write(chat, 1_500_000_000, TS.serialize_cdr(_string("mid"), STRING))
    for path in (out, out / "sq.db3"):
        with open_bag(path) as bag:
            assert bag.topics() == {"/img": IMAGE, "/chat": STRING}
            assert bag.message_counts() == {"/img": 3, "/chat": 1}
            got = [(m.topic, m.log_time_ns) for m in bag.messages()]
            assert got == [("/img", 0), ("/img", 10**9), ("/chat", 15 * 10**8), ("/img", 2 * 10**9)]
            (last,) = [m.msg for m in bag.messages(["/img"]) if m.log_time_ns == 2 * 10**9]
            np.testing.assert_array_equal(image_to_rgb(last), np.full((2, 3, 3), 20, np.uint8))


def _write_plain_mcap(path: Path, profile: str) -> None:
    """An mcap written with the mcap library: ros2msg schemas, CDR payloads from rosbags."""
    with path.open("wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile=profile, library="test-writer")
        channels = {}
        for topic, msgtype in (("/img", IMAGE), ("/chat", STRING)):
            msgdef, _ = TS.generate_msgdef(msgtype, ros_version=2)
            schema = writer.register_schema(msgtype, "ros2msg", msgdef.encode())
            channels[topic] = writer.register_channel(topic, "cdr", schema)
        json_schema = writer.register_schema("Note", "jsonschema", b"{}")
        channels["/json"] = writer.register_channel("/json", "json", json_schema)
        for t_s, topic, payload in (
            (3, "/img", TS.serialize_cdr(_image(30, 3), IMAGE)),
            (1, "/img", TS.serialize_cdr(_image(10, 1), IMAGE)),
            (2, "/chat", TS.serialize_cdr(_string("two"), STRING)),
            (2, "/json", b'{"a": 1}'),
        ):
            t_ns = t_s * 10**9
            writer.add_message(channels[topic], t_ns, bytes(payload), publish_time=t_ns)
        writer.finish()


@pytest.mark.parametrize("profile", ["", "ros2"])
def test_reads_plain_mcap_written_with_mcap_library(tmp_path: Path, profile: str) -> None:
    path = tmp_path / "plain.mcap"
    _write_plain_mcap(path, profile)
    with open_bag(path) as bag:
        assert bag.topics() == {"/img": IMAGE, "/chat": STRING, "/json": "Note"}
        assert bag.message_counts() == {"/img": 2, "/chat": 1, "/json": 1}
        msgs = list(bag.messages(["/img", "/chat"]))
        got = [(m.topic, m.log_time_ns) for m in msgs]
        assert got == [("/img", 10**9), ("/chat", 2 * 10**9), ("/img", 3 * 10**9)]
        assert msgs[1].msg.data == "two"
        np.testing.assert_array_equal(image_to_rgb(msgs[2].msg), np.full((2, 3, 3), 30, np.uint8))
        with pytest.raises(BagError, match="'/json'.*encoding 'json'; only 'cdr'"):
            list(bag.messages(["/json"]))


def test_require_topic_lists_topics_or_names_types(sequence_bag: Path) -> None:
    with open_bag(sequence_bag) as bag:
        assert bag.require_topic("/camera/image_raw", IMAGE) == IMAGE
        either = {"geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry"}
        assert bag.require_topic("/camera/pose", either) == "geometry_msgs/msg/PoseStamped"
        with pytest.raises(BagError) as absent:
            bag.require_topic("/camera/odom", "nav_msgs/msg/Odometry")
        text = str(absent.value)
        assert "no topic '/camera/odom'" in text
        for topic in ("image_raw", "camera_info", "pose", "depth_gt"):
            assert f"/camera/{topic} (" in text
        assert "/camera/pose (geometry_msgs/msg/PoseStamped)" in text
        expected = r"'/camera/pose'.*has type 'geometry_msgs/msg/PoseStamped', expected 'nav_msgs/"
        with pytest.raises(BagError, match=expected):
            bag.require_topic("/camera/pose", "nav_msgs/msg/Odometry")
        with pytest.raises(BagError, match=r"no topic '/nope'; it has: /camera/camera_info"):
            list(bag.messages(["/nope"]))


def test_missing_path(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        open_bag(tmp_path / "absent")


def test_folder_without_metadata_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match="not a rosbag2 folder.*metadata.yaml.*notes.txt"):
        open_bag(tmp_path)


@pytest.mark.parametrize("name", ["notes.txt", "garbage.mcap", "garbage.db3", "empty.mcap"])
def test_garbage_files_are_not_bags(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_bytes(b"" if name.startswith("empty") else bytes(range(256)) * 4)
    with pytest.raises(BagError, match="is not a bag") as err:
        open_bag(path)
    assert str(path) in str(err.value)


def test_garbage_after_mcap_magic_is_corrupt(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    with pytest.raises(BagError, match="corrupt or truncated"):
        open_bag(path)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.98])
def test_truncated_mcap_bag_keeps_every_complete_chunk(tmp_path: Path, sequence_bag: Path, fraction: float) -> None:
    """A cut-off mcap reads up to its last complete chunk, then BagError; a cut summary loses nothing."""
    storage = sequence_bag / "seq.mcap"
    with open_bag(sequence_bag) as bag:
        full = [(m.topic, m.log_time_ns) for m in bag.messages()]
    data = storage.read_bytes()
    storage.write_bytes(data[: int(len(data) * fraction)])
    for path in (sequence_bag, storage):
        got: list[tuple[str, int]] = []
        try:
            with open_bag(path) as bag:
                got.extend((m.topic, m.log_time_ns) for m in bag.messages())
        except BagError as err:
            assert "corrupt or truncated" in str(err)
            assert got != full
        assert got == full[: len(got)]
    if fraction == 0.98:  # only the summary is cut: every message is still there
        assert got == full


@pytest.mark.parametrize("fraction", [0.3, 0.9])
def test_truncated_sqlite3_bag_is_corrupt(tmp_path: Path, fraction: float) -> None:
    out = tmp_path / "sq"
    with Writer(out, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connection = writer.add_connection("/img", IMAGE, typestore=TS)
        for i in range(40):
            writer.write(connection, i, TS.serialize_cdr(_image(i, i), IMAGE))
    storage = out / "sq.db3"
    data = storage.read_bytes()
    storage.write_bytes(data[: int(len(data) * fraction)])
    for path in (out, storage):
        with pytest.raises(BagError, match="corrupt or truncated"):
            with open_bag(path) as bag:
                list(bag.messages())


def test_metadata_without_storage_file_is_corrupt(sequence_bag: Path) -> None:
    (sequence_bag / "seq.mcap").unlink()
    with pytest.raises(BagError, match="seq.mcap"):
        open_bag(sequence_bag)


def test_unparsable_metadata_is_corrupt(tmp_path: Path, sequence_bag: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(sequence_bag, copy)
    (copy / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(BagError, match="corrupt or truncated"):
        open_bag(copy)
