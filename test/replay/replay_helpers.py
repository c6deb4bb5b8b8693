"""Helpers of the replay tests (imported by test/replay/conftest.py and the tests): sequence, bag readers."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.msgs.image import image_to_depth
from maskmvs_ros.types import SequenceFrame

H, W = 64, 80
NET_H, NET_W = 32, 40  # exactly half: nearest-neighbour GT reduction is gt[::2, ::2]
FAST = {
    "method": "planesweep",
    "device": "cpu",
    "threads": 1,
    "network_height": NET_H,
    "network_width": NET_W,
    "num_planes": 12,
    "min_baseline_m": 0.05,
}  # short synthetic scans: keep the 5 cm floor


def fast_args() -> list[str]:
    """:data:`FAST` as ``maskmvs replay`` arguments."""
    args = ["--method", str(FAST["method"]), "--device", str(FAST["device"])]
    for name, value in FAST.items():
        if name not in ("method", "device"):
            args += ["--set", f"{name}={value}"]
    return args


TS = get_typestore(Stores.ROS2_JAZZY)


@functools.lru_cache(maxsize=2)
def sequence(frames: int = 10) -> tuple[SequenceFrame, ...]:
    """A textured sideways scan, 80x64 px, 10 Hz (seed 3): most frames find neighbours."""
    cfg = SyntheticConfig(
        width=W, height=H, frames=frames, seed=3, trajectory="sideways", fps=10.0, low_texture_fraction=0.0
    )
    return tuple(generate_sequence(cfg))


def read_rosbags(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Every message of a bag read with rosbags: topic -> [(log_time_ns, msg)]."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path], default_typestore=TS) as reader:
        for connection, t, raw in reader.messages():
            out.setdefault(connection.topic, []).append((t, reader.deserialize(raw, connection.msgtype)))
    return out


def read_mcap(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Every message of a bag's .mcap read with the mcap library (CDR decoded by schema name)."""
    files = [path] if path.is_file() else sorted(path.glob("*.mcap"))
    assert len(files) == 1, files
    out: dict[str, list[tuple[int, Any]]] = {}
    with files[0].open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            out.setdefault(channel.topic, []).append((message.log_time, TS.deserialize_cdr(message.data, schema.name)))
    return out


def depth_by_stamp(
    messages: dict[str, list[tuple[int, Any]]], topic: str = "/camera/depth/image_rect"
) -> dict[int, np.ndarray]:
    """Depth images of ``topic`` keyed by header stamp (ns)."""
    return {
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: image_to_depth(m).copy()
        for _, m in messages.get(topic, [])
    }


def frame_messages(
    frames, types=None, pose_delay_ns: int = 0, frame_id: str = "camera_optical_frame", compressed: bool = False
):
    """(topic, log_time_ns, msgtype, msg) of a sequence bag's four topics, in write order per frame.

    With ``pose_delay_ns`` each pose is stamped and logged that much after its image. ``compressed`` writes
    the image as JPEG (q90) and the ground truth as ``16UC1; compressedDepth png`` CompressedImages.
    """
    from maskmvs_ros.msgs.camera_info import camera_info_from_K
    from maskmvs_ros.msgs.compressed import compressed_depth_from_depth, compressed_from_rgb
    from maskmvs_ros.msgs.flavours import make_header, rosbags_types
    from maskmvs_ros.msgs.image import depth_to_image, image_from_numpy
    from maskmvs_ros.msgs.pose import pose_stamped_from_matrix

    types = types or rosbags_types(TS)
    out = []
    for f in frames:
        header = make_header(f.stamp_ns, frame_id, types)
        h, w = f.image_hw3.shape[:2]
        if compressed:
            out.append(("/camera/image_raw", f.stamp_ns, COMPRESSED, compressed_from_rgb(f.image_hw3, header, types)))
        else:
            out.append(("/camera/image_raw", f.stamp_ns, IMAGE, image_from_numpy(f.image_hw3, "rgb8", header, types)))
        out.append(("/camera/camera_info", f.stamp_ns, INFO, camera_info_from_K(f.K_33, w, h, header, types)))
        if np.all(np.isfinite(f.world_T_cam)):
            t = f.stamp_ns + pose_delay_ns
            out.append(
                (
                    "/camera/pose",
                    t,
                    POSE,
                    pose_stamped_from_matrix(f.world_T_cam, make_header(t, "world", types), types),
                )
            )
        if compressed:
            out.append(
                ("/camera/depth_gt", f.stamp_ns, COMPRESSED, compressed_depth_from_depth(f.depth_hw, header, types))
            )
        else:
            out.append(("/camera/depth_gt", f.stamp_ns, IMAGE, depth_to_image(f.depth_hw, header, types)))
    return out


IMAGE, INFO, POSE = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "geometry_msgs/msg/PoseStamped"
COMPRESSED = "sensor_msgs/msg/CompressedImage"


def write_rosbag2(path: Path, messages, storage: str = "sqlite3") -> Path:
    """A rosbag2 bag (rosbags' own writer, sqlite3 or mcap storage) of ``frame_messages`` output."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connections = {}
        for topic, t, msgtype, msg in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=TS)
            writer.write(connections[topic], t, TS.serialize_cdr(msg, msgtype))
    return path


def write_plain_mcap(path: Path, messages) -> Path:
    """A plain .mcap written with the mcap library (no ros2 profile, ros2msg schemas, CDR payloads)."""
    from mcap.writer import Writer as McapWriter

    with path.open("wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="", library="replay-test")
        channels = {}
        for topic, t, msgtype, msg in messages:
            if topic not in channels:
                msgdef, _ = TS.generate_msgdef(msgtype, ros_version=2)
                schema = writer.register_schema(msgtype, "ros2msg", msgdef.encode())
                channels[topic] = writer.register_channel(topic, "cdr", schema)
            writer.add_message(channels[topic], t, bytes(TS.serialize_cdr(msg, msgtype)), publish_time=t)
        writer.finish()
    return path
