"""A camera + SLAM stand-in in its own process (run by test_node_stream.py): plays a recorded sequence.

The sequence is an .npz (``save_frames``: stamps_ns, images_nhw3, K_33, world_T_cams_n44); ``--frames`` plays its
first N frames.

Each frame: camera_info and the image (rgb8 on ``image``, or JPEG q90 on ``image/compressed``) at ``--rate``,
and its pose ``--pose-delay`` s later (negative: before the image, back to back), as a PoseStamped on ``pose``
or, with ``--pose-source tf``, as ``map -> camera_link`` on /tf with ``camera_link -> <frame_id>`` latched on
/tf_static. Reliable QoS, keep last 10. It waits until the node subscribes to all of them, plays, and prints the
image stamps (ns) as one JSON line. Run with ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE set.

``--flood-hz`` also publishes tiny malformed Images (12 bytes for a claimed 640x480 rgb8) and CameraInfos (no
focal length), alternately, at that rate from their own writers while the sequence plays (with
``--flood-window S`` only from S to 2S s, 3S to 4S s, ... after the first image), each stamped after the last
good image so that it passes the stamp order; a JSON line ``{"flood_sent": {...}, "flood_hz": ...}`` (the rate
while on) comes before the stamps.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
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


class _Flood:
    """Tiny malformed Images and CameraInfos at ``rate_hz``, alternately, on writers of their own (keep last 50);
    with ``window_s`` > 0 only in the odd windows of that length (s) after :meth:`start`.
    """

    def __init__(self, node, rate_hz: float, last_good_ns, window_s: float = 0.0) -> None:
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_image = node.create_publisher(Image, "image", qos)
        self.pub_info = node.create_publisher(CameraInfo, "camera_info", qos)
        self.rate_hz, self.last_good_ns, self.window_s = rate_hz, last_good_ns, window_s
        self.sent = {"image": 0, "camera_info": 0}
        header = make_header(0, FRAME_ID, T)  # built once, only the stamps change: the publisher's CPU goes to DDS
        self._image = Image(header=header, height=480, width=640, encoding="rgb8", step=1920)
        self._image.data = bytes(12)
        self._info = camera_info_from_K(np.eye(3), 640, 480, make_header(0, FRAME_ID, T), T)
        self._info.k = np.zeros(9)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._t0 = time.monotonic()
        self._thread.start()

    def _run(self) -> None:
        n, k, last = 0, 0, None
        while not self._stop.is_set():
            if self.window_s > 0 and int((time.monotonic() - self._t0) / self.window_s) % 2 == 0:
                time.sleep(0.001)  # a window without the flood
                n = int((time.monotonic() - self._t0) * self.rate_hz)
                continue
            good = self.last_good_ns()
            k = k + 1 if good == last else 1  # after the last good image, before the next
            last = good
            msg, pub, kind = (
                (self._image, self.pub_image, "image") if n % 2 == 0 else (self._info, self.pub_info, "camera_info")
            )
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(good + k * 1000, 1_000_000_000)
            pub.publish(msg)
            self.sent[kind] += 1
            n += 1
            time.sleep(max(0.0, self._t0 + n / self.rate_hz - time.monotonic()))

    def stop(self) -> dict:
        """Stop; what was sent and at what rate (Hz)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        elapsed_s = time.monotonic() - self._t0
        if self.window_s > 0:  # the time in odd windows
            whole, rest = divmod(elapsed_s, 2 * self.window_s)
            elapsed_s = whole * self.window_s + max(0.0, rest - self.window_s)
        return {"flood_sent": self.sent, "flood_hz": sum(self.sent.values()) / elapsed_s}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", required=True, help=".npz written by save_frames")
    parser.add_argument("--frames", type=int, default=0, help="play the first N (0: all)")
    parser.add_argument("--rate", type=float, default=15.0, help="Hz")
    parser.add_argument("--pose-delay", type=float, default=0.05, help="s after its image (< 0: just before)")
    parser.add_argument("--transport", choices=("raw", "compressed"), default="raw")
    parser.add_argument("--pose-source", choices=("topic", "tf"), default="topic")
    parser.add_argument("--flood-hz", type=float, default=0.0, help="bad Images + CameraInfos a second (0: none)")
    parser.add_argument("--flood-window", type=float, default=0.0, help="s: flood in every second window only")
    args = parser.parse_args()
    with np.load(args.sequence) as seq:  # each seq[key] reads the array from the file again
        stamps_ns, images, K_33, poses = (seq[k] for k in ("stamps_ns", "images_nhw3", "K_33", "world_T_cams_n44"))
    n = args.frames or len(stamps_ns)
    height, width = images.shape[1:3]
    frames = [
        SequenceFrame(stamp_ns=int(stamps_ns[i]), image_hw3=images[i], K_33=K_33, world_T_cam=poses[i])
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

    last_good_ns = [frames[0].stamp_ns - 100_000_000]
    flood = _Flood(node, args.flood_hz, lambda: last_good_ns[0], args.flood_window) if args.flood_hz > 0 else None
    pubs = [pub_image, pub_info, pub_pose] + ([flood.pub_image, flood.pub_info] if flood is not None else [])
    deadline = time.monotonic() + 60.0
    while any(p.get_subscription_count() == 0 for p in pubs):
        if time.monotonic() > deadline:
            print("stream_publisher: the node did not subscribe within 60 s", file=sys.stderr)
            return 1
        time.sleep(0.05)
    time.sleep(1.0)  # let both ends of every match settle
    events = []  # (due s after start, order at equal times, kind, frame)
    for i, frame in enumerate(frames):
        events += [(i / args.rate, 1, "image", frame), (i / args.rate + args.pose_delay, 0, "pose", frame)]
    t0 = time.monotonic()
    if flood is not None:
        flood.start()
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
        last_good_ns[0] = frame.stamp_ns
    if flood is not None:
        print(json.dumps(flood.stop()), flush=True)
    time.sleep(1.0)  # let reliable repairs finish before the writers go
    print(json.dumps([f.stamp_ns for f in frames]), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
