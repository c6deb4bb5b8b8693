"""Measure delivery of large rgb8 images between two processes over this machine's DDS.

Usage (from the repo root, with the venv's python; DDS stays on localhost)::

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=82 .venv/bin/python scripts/dds_delivery.py \
        --size 640x480 --rate 15 --qos best_effort --frames 60 [--profile config/fastdds_large_images.xml]

The subscriber runs here; the publisher is a child process (this script with ``--publish``), each with a
small PoseStamped published right after each image on the same participant (as a SLAM node would).
Prints one line: images and poses received of sent, and the receive latency (p50 / max, ms).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image


def qos(name: str) -> QoSProfile:
    """Keep-last-10 QoS, reliable or best effort."""
    rel = ReliabilityPolicy.RELIABLE if name == "reliable" else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=rel)


def publish(args: argparse.Namespace) -> int:
    """The publisher process: images of ``--size`` at ``--rate``."""
    w, h = (int(v) for v in args.size.split("x"))
    rclpy.init()
    node = rclpy.create_node("dds_delivery_pub")
    pub = node.create_publisher(Image, "dds_test/image", qos(args.qos))
    pub_pose = node.create_publisher(PoseStamped, "dds_test/pose", qos(args.qos))
    deadline = time.monotonic() + 20
    while (pub.get_subscription_count() == 0 or pub_pose.get_subscription_count() == 0) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 255, (h, w, 3), dtype=np.uint8).tobytes()
    t0 = time.monotonic()
    for i in range(args.frames):
        msg = Image(height=h, width=w, encoding="rgb8", step=3 * w, data=pixels)
        stamp = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
        msg.header.frame_id = str(i)
        pose = PoseStamped()
        pose.header = msg.header
        if args.pose_first:
            pub_pose.publish(pose)
        pub.publish(msg)
        if not args.pose_first:
            pub_pose.publish(pose)
        time.sleep(max(0.0, t0 + (i + 1) / args.rate - time.monotonic()))
    time.sleep(3.0)  # let reliable repairs finish
    node.destroy_node()
    rclpy.shutdown()
    return 0


def measure(args: argparse.Namespace) -> int:
    """Start a publisher and count what arrives."""
    env = dict(os.environ)
    if args.profile:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = os.path.abspath(args.profile)
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTRTPS_DEFAULT_PROFILES_FILE"]
    rclpy.init()
    node = rclpy.create_node("dds_delivery_sub")
    lock = threading.Lock()
    latency_ms: list[float] = []
    pose_ms: list[float] = []

    def on_image(msg: Image) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        with lock:
            latency_ms.append((time.time_ns() - stamp) * 1e-6)

    def on_pose(msg: PoseStamped) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        with lock:
            pose_ms.append((time.time_ns() - stamp) * 1e-6)

    node.create_subscription(Image, "dds_test/image", on_image, qos(args.qos))
    node.create_subscription(PoseStamped, "dds_test/pose", on_pose, qos(args.qos))
    cmd = [
        sys.executable,
        __file__,
        "--publish",
        "--size",
        args.size,
        "--rate",
        str(args.rate),
        "--qos",
        args.qos,
        "--frames",
        str(args.frames),
    ] + (["--pose-first"] if args.pose_first else [])
    child = subprocess.Popen(cmd, env=env)
    while child.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.05)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    lat, plat = np.asarray(latency_ms), np.asarray(pose_ms)
    p50 = float(np.median(lat)) if lat.size else float("nan")
    pmax = float(lat.max()) if lat.size else float("nan")
    print(
        f"{args.size} {args.rate:g} Hz {args.qos} "
        f"profile={os.path.basename(args.profile) if args.profile else 'default'}: "
        f"images {lat.size}/{args.frames} (latency p50 {p50:.1f} ms, max {pmax:.1f} ms), "
        f"poses {plat.size}/{args.frames} (max {plat.max() if plat.size else float('nan'):.1f} ms)"
    )
    node.destroy_node()
    rclpy.shutdown()
    return child.returncode


def main() -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--rate", type=float, default=15.0)
    parser.add_argument("--qos", choices=("reliable", "best_effort"), default="best_effort")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--profile", default="", help="Fast DDS XML profile for both processes")
    parser.add_argument("--pose-first", action="store_true", help="publish each pose before its image")
    parser.add_argument("--publish", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    return publish(args) if args.publish else measure(args)


if __name__ == "__main__":
    sys.exit(main())
