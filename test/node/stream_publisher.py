"""A camera + SLAM stand-in in its own process (run by test_node_stream.py): plays a recorded sequence.

The sequence is an .npz (``save_frames``: stamps_ns, images_nhw3, K_33, world_T_cams_n44); ``--frames`` plays its
first N frames.

Each frame: camera_info and the image (rgb8 on ``image``, or JPEG q90 on ``image/compressed``) at ``--rate``,
and its pose ``--pose-delay`` s later (negative: before the image, back to back), as a PoseStamped on ``pose``
or, with ``--pose-source tf``, as ``map -> camera_link`` on /tf with ``camera_link -> <frame_id>`` latched on
/tf_static. Reliable QoS, keep last 10. It waits until the node subscribes to all of them, plays, and prints the
image stamps (ns) as one JSON line. Run with ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE set.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from maskmvs_ros.msgs import (
    BODY_T_OPTICAL,
    camera_info_from_K,
    compressed_from_rgb,
    image_from_numpy,
    make_header,
    pose_stamped_from_matrix,
    rclpy_types,
    transform_stamped_from_matrix,
)
from maskmvs_ros.types import SequenceFrame

T = rclpy_types()
FRAME_ID = "camera_color_optical_frame"
LINK_T_OPTICAL = BODY_T_OPTICAL.copy()
LINK_T_OPTICAL[:3, 3] = (0.0, -0.015, 0.0)  # the static extrinsic on /tf_static (m)


def save_frames(path: str, frames: list[SequenceFrame]) -> None:
    """Write ``frames`` (one camera) for ``--sequence``."""
    np.savez(
        path,
        stamps_ns=np.array([f.stamp_ns for f in frames], np.int64),
        images_nhw3=np.stack([f.image_hw3 for f in frames]),
        K_33=frames[0].K_33,
        world_T_cams_n44=np.stack([f.world_T_cam for f in frames]),
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", required=True, help=".npz written by save_frames")
    parser.add_argument("--frames", type=int, default=0, help="play the first N (0: all)")
    parser.add_argument("--rate", type=float, default=15.0, help="Hz")
    parser.add_argument("--pose-delay", type=float, default=0.05, help="s after its image (< 0: just before)")
    parser.add_argument("--transport", choices=("raw", "compressed"), default="raw")
    parser.add_argument("--pose-source", choices=("topic", "tf"), default="topic")
    args = parser.parse_args()
    seq = np.load(args.sequence)
    n = args.frames or len(seq["stamps_ns"])
    K_33 = seq["K_33"]
    height, width = seq["images_nhw3"].shape[1:3]
    frames = [
        SequenceFrame(
            stamp_ns=int(seq["stamps_ns"][i]),
            image_hw3=seq["images_nhw3"][i],
            K_33=K_33,
            world_T_cam=seq["world_T_cams_n44"][i],
        )
        for i in range(n)
    ]
    rclpy.init()
    node = rclpy.create_node("stream_publisher")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    compressed = args.transport == "compressed"
    pub_image = node.create_publisher(
        CompressedImage if compressed else Image, "image/compressed" if compressed else "image", qos
    )
    pub_info = node.create_publisher(CameraInfo, "camera_info", qos)
    if args.pose_source == "tf":
        from tf2_msgs.msg import TFMessage  # built by `make tf2-msgs`

        pub_pose = node.create_publisher(TFMessage, "/tf", qos)
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        pub_static = node.create_publisher(TFMessage, "/tf_static", latched)
        static = transform_stamped_from_matrix(LINK_T_OPTICAL, make_header(0, "camera_link", T), FRAME_ID, T)
        pub_static.publish(TFMessage(transforms=[static]))
    else:
        pub_pose = node.create_publisher(PoseStamped, "pose", qos)

    def pose_msg(frame):
        header = make_header(frame.stamp_ns, "map", T)
        if args.pose_source == "tf":
            map_T_link = frame.world_T_cam @ np.linalg.inv(LINK_T_OPTICAL)
            return TFMessage(transforms=[transform_stamped_from_matrix(map_T_link, header, "camera_link", T)])
        return pose_stamped_from_matrix(frame.world_T_cam, header, T)

    deadline = time.monotonic() + 60.0
    while any(p.get_subscription_count() == 0 for p in (pub_image, pub_info, pub_pose)):
        if time.monotonic() > deadline:
            print("stream_publisher: the node did not subscribe within 60 s", file=sys.stderr)
            return 1
        time.sleep(0.05)
    time.sleep(1.0)  # let both ends of every match settle
    events = []  # (due s after start, order at equal times, kind, frame)
    for i, frame in enumerate(frames):
        events += [(i / args.rate, 1, "image", frame), (i / args.rate + args.pose_delay, 0, "pose", frame)]
    t0 = time.monotonic()
    for due_s, _, kind, frame in sorted(events, key=lambda e: e[:2]):
        time.sleep(max(0.0, t0 + max(due_s, 0.0) - time.monotonic()))
        if kind == "pose":
            pub_pose.publish(pose_msg(frame))
            continue
        header = make_header(frame.stamp_ns, FRAME_ID, T)
        pub_info.publish(camera_info_from_K(K_33, width, height, header, T))
        pub_image.publish(
            compressed_from_rgb(frame.image_hw3, header, T, "jpeg", 90)
            if compressed
            else image_from_numpy(np.ascontiguousarray(frame.image_hw3), "rgb8", header, T)
        )
    time.sleep(1.0)  # let reliable repairs finish before the writers go
    print(json.dumps([f.stamp_ns for f in frames]), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
