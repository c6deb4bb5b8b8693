"""Hostile rates and values over real DDS: a 1 kHz flood of tiny bad Images and CameraInfos beside a
640x480 good stream, and seeded random field values for every input type. The node stays up, the good
frames still come out, and its counters add up.

The flood test runs every process on the shipped Fast DDS profile (config/fastdds_large_images.xml, set in
test/conftest.py), as a
system with 640x480 images should: on the default 512 KB shared-memory segment the flood's small samples
recycle the buffers of a 921 KB image's fragments, and DDS lost 7 and 17 of the 40 good images (2 runs)
before any callback of the node ran (README, "Hostile rates and values"). Fast DDS reads the profile once
per process, so the publisher is a process of its own (stream_publisher.py --flood-hz).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import cv2
import pytest
from conftest import node_env
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image, RegionOfInterest
from stream_publisher import save_frames

from maskmvs_ros.core.geometry.poses import scale_intrinsics
from maskmvs_ros.msgs import make_header, rclpy_types

DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own domain (the Makefile or the caller sets it)
T = rclpy_types()
MS = 1_000_000
FLOOD_HZ = 1000.0
RATE_HZ = 20.0
WINDOW_S = 1.0
PUBLISHER = Path(__file__).with_name("stream_publisher.py")


class FloodPass(NamedTuple):
    """One play of the stream with the flood: what was sent, the node's diagnostics before and after, the depth."""

    stamps: list[int]  # the good images' stamps (ns)
    flood: dict  # the publisher's flood line
    start: dict[str, str]  # diagnostics before the pass (idle)
    diag: dict[str, str]  # diagnostics after it (idle)
    depth: set[int]  # stamps with depth, every pass so far
    share: dict[bool, tuple[int, int]]  # flood on -> (frames, with depth)
    ratio: float  # depth share during the flood / between


def _vga(frames):
    """The textured scan at 640x480 (K scaled to match)."""
    h, w = frames[0].image_hw3.shape[:2]
    K = scale_intrinsics(frames[0].K_33, (h, w), (480, 640))
    return [cv2.resize(f.image_hw3, (640, 480), interpolation=cv2.INTER_LINEAR) for f in frames], K


def _there_and_back(frames, images, K, first_ns: int, times: int) -> list:
    """The scan forwards then backwards, ``times`` over, at 640x480 with 100 ms stamps from ``first_ns``."""
    order = (list(range(len(frames))) + list(range(len(frames)))[::-1]) * times
    return [
        dataclasses.replace(frames[i], image_hw3=images[i], K_33=K, stamp_ns=first_ns + n * 100 * MS)
        for n, i in enumerate(order)
    ]


def _publish(sequence: Path, env: dict[str, str], *flood: str) -> tuple[list[int], dict]:
    """Run stream_publisher.py on ``sequence`` at 20 Hz (with the ``flood`` arguments); the image stamps it
    published and its flood line (empty without a flood).
    """
    published = subprocess.run(
        [sys.executable, str(PUBLISHER), "--sequence", str(sequence), "--rate", str(RATE_HZ), "--pose-delay", "0.01"]
        + list(flood),
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert published.returncode == 0, published.stderr
    lines = published.stdout.strip().splitlines()
    return json.loads(lines[-1]), json.loads(lines[-2]) if flood else {}


@pytest.mark.timeout(180)
def test_a_1khz_burst_of_bad_messages_is_counted_and_costs_the_good_stream_little_depth(
    start_node, make_harness, fast_params, textured_frames, tmp_path
):
    """A 640x480 stream at 20 Hz, faster than the node's inference (so the share of frames that give depth
    measures the CPU inference gets), for 16 s; in every second 1 s window a 1 kHz flood of tiny bad Images and
    CameraInfos. Frames published during the flood give at least 75% of the depth share of those between (the
    control, interleaved, so a machine whose load changes meets both alike), and every message is counted.

    The good stream and the flood come from one publisher process (stream_publisher.py) that starts on the
    large-images profile (test/conftest.py): Fast DDS reads it once per process, when its first participant is
    made.
    """
    env = node_env(DOMAIN)  # on the shipped Fast DDS profile (test/conftest.py)
    images, K = _vga(textured_frames)
    node = start_node(fast_params, DOMAIN)  # on the profile too: node_env passes the environment on
    harness = make_harness(DOMAIN, keep_arrays=False)
    harness.wait_for_node(node, inputs=[])
    warm_up = tmp_path / "warm_up.npz"  # the first inferences are slower
    save_frames(str(warm_up), _there_and_back(textured_frames, images, K, 1_000 * MS, 1)[:20])
    warm_stamps, _ = _publish(warm_up, env)
    harness.wait_idle(20, timeout=20.0)
    published = set(warm_stamps)  # every good image stamp of the test

    def flood_pass(k: int) -> FloodPass:
        """Play the stream with the flood once (stamps after every earlier pass)."""
        sequence = tmp_path / f"stream_{k}.npz"
        frames = _there_and_back(textured_frames, images, K, k * 1_000_000 * MS, 4)  # a gap: the keyframes reset
        save_frames(str(sequence), frames)
        start = harness.latest_diagnostics()  # idle: after the warm-up or the pass before
        stamps, flood = _publish(sequence, env, "--flood-hz", str(FLOOD_HZ), "--flood-window", str(WINDOW_S))
        assert stamps == [f.stamp_ns for f in frames]
        published.update(stamps)
        diag = harness.wait_idle(int(start["frames_in"]) + len(frames), timeout=20.0)
        assert node.alive(), node.stderr
        depth = set(harness.outputs())
        share = {}  # flood on -> (frames, with depth): the first window (keyframes build up) and 0.2 s after each
        for i, stamp in enumerate(stamps):  # change (inference lags the flood) left out
            window, into = divmod(i / RATE_HZ, WINDOW_S)
            if window >= 1 and into >= 0.2:
                total, out = share.get(window % 2 == 1, (0, 0))
                share[window % 2 == 1] = (total + 1, out + (stamp in depth))
        ratio = (share[True][1] / share[True][0]) / (share[False][1] / share[False][0])
        return FloodPass(stamps, flood, start, diag, depth, share, ratio)

    # The ratio measures the CPU share inference keeps; a machine whose load jumps inside one pass can push it
    # under the bar (0.65 once in about 15 passes beside a training run, 0.82-0.96 otherwise), so a pass below
    # it is played once more and the second decides. The code before session 7's pacer failed 6 of 7 runs of
    # one pass (session 6's drain alone gave 0.70 and 0.78).
    passes = [flood_pass(1)]
    if passes[0].ratio < 0.75:
        passes.append(flood_pass(2))
    stamps, flood, start, diag, depth, share, ratio = passes[-1]
    ratios = [p.ratio for p in passes]

    def count(key: str) -> int:
        return int(diag.get(key, 0)) - int(start.get(key, 0))

    sent, rate_hz = flood["flood_sent"], flood["flood_hz"]
    bad_images, bad_infos = count("bad_message.topic.image"), count("bad_message.topic.camera_info")
    good_in = count("frames_in") - bad_images
    print(
        f"\nflood {rate_hz:.0f} Hz while on: sent {sent}, refused image {bad_images} camera_info {bad_infos}; "
        f"good {len(stamps)}: received {good_in}, depth {len(depth & set(stamps))}; (frames, depth) during the "
        f"flood {share[True]}, between {share[False]}: ratio {ratio:.2f} (passes: {ratios}); {diag}"
    )
    assert rate_hz > 0.7 * FLOOD_HZ, f"the flood reached only {rate_hz:.0f} Hz"
    # Each input callback drains its topic's queue (rclpy's executor alone takes one message per wait cycle),
    # in batches during the flood, and the inputs keep the last 32: the node took all of it in 9 of 10 runs here
    # (99.5% in the other).
    assert 0.1 * sent["image"] < bad_images <= sent["image"], diag
    assert 0.1 * sent["camera_info"] < bad_infos <= sent["camera_info"], diag
    assert count("bad_message.total") == bad_images + bad_infos
    assert count("dropped.bad_message") == bad_images
    assert harness.frames_accounted(diag), diag
    # The good images are not lost: each gives depth or a normal drop (busy, no_neighbours), counted above.
    assert good_in >= 0.9 * len(stamps), f"only {good_in} of {len(stamps)} good images received: {diag}"
    assert depth <= published
    assert ratio >= 0.75, f"the flood took {1 - ratio:.0%} of the depth maps: {share}"
    assert node.stop() == 0 and "Traceback" not in node.stderr


_ENCODINGS = ["rgb8", "bgr8", "rgba8", "mono8", "mono16", "16UC1", "32FC1", "yuv422", "", "rgb8 ", "bayer_rggb8"]
_MODELS = ["plumb_bob", "rational_polynomial", "equidistant", "", "fisheye", "weird"]


def _u32(rng: random.Random) -> int:
    return rng.choice([0, 1, 2, 3, 639, 640, 641, 4096, 65535, 100_000, 2**31 - 1, 2**32 - 1, rng.randrange(2**32)])


def _f64(rng: random.Random) -> float:
    return rng.choice([0.0, -0.0, 1.0, -1.0, 1e-300, 1e300, math.inf, -math.inf, math.nan, rng.uniform(-1e3, 1e3)])


def _fuzz_image(rng: random.Random, header) -> Image:
    msg = Image(
        header=header,
        height=_u32(rng),
        width=_u32(rng),
        encoding=rng.choice(_ENCODINGS),
        is_bigendian=rng.randrange(2),
        step=_u32(rng),
    )
    msg.data = rng.randbytes(rng.choice([0, 1, 7, 1000, 320 * 240 * 3, rng.randrange(1 << 20)]))
    return msg


def _fuzz_info(rng: random.Random, header) -> CameraInfo:
    info = CameraInfo(
        header=header,
        height=_u32(rng),
        width=_u32(rng),
        distortion_model=rng.choice(_MODELS),
        binning_x=_u32(rng),
        binning_y=_u32(rng),
    )
    info.d = [_f64(rng) for _ in range(rng.choice([0, 1, 4, 5, 8, 14, 100]))]
    info.k = [_f64(rng) if rng.random() < 0.5 else v for v in (320.0, 0.0, 320.0, 0.0, 320.0, 240.0, 0.0, 0.0, 1.0)]
    info.r = [_f64(rng) for _ in range(9)]
    info.p = [_f64(rng) for _ in range(12)]
    info.roi = RegionOfInterest(
        x_offset=_u32(rng), y_offset=_u32(rng), height=_u32(rng), width=_u32(rng), do_rectify=bool(rng.randrange(2))
    )
    return info


def _fuzz_pose(rng: random.Random, header) -> PoseStamped:
    msg = PoseStamped(header=header)
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = (_f64(rng) for _ in range(3))
    q.x, q.y, q.z, q.w = (_f64(rng) for _ in range(4))
    return msg


@pytest.mark.timeout(180)
def test_random_field_values_of_every_input_type_keep_the_node_up(
    start_node, make_harness, fast_params, textured_frames
):
    """Seeded: 120 random Images, CameraInfos and PoseStampeds each among 20 good frames, then 20 good ones."""
    rng = random.Random(15)
    node = start_node(fast_params, DOMAIN)
    harness = make_harness(DOMAIN, keep_arrays=False)
    harness.wait_for_node(node)
    makers = [
        ("image", harness.pub_image, _fuzz_image),
        ("camera_info", harness.pub_info, _fuzz_info),
        ("pose", harness.pub_pose, _fuzz_pose),
    ]
    frames = textured_frames
    sent_fuzz, t0 = dict.fromkeys(("image", "camera_info", "pose"), 0), time.monotonic()
    for i, frame in enumerate(frames):
        harness.publish_frame(frame, order=("info", "image", "pose"))
        if i < 20:
            for _ in range(18):
                kind, pub, make = rng.choice(makers)
                stamp = max(0, frame.stamp_ns + rng.choice([-1, 0, 1, 30, 50, 99]) * MS)
                frame_id = rng.choice([harness.frame_id, "map", "", "x" * 300])
                pub.publish(make(rng, make_header(stamp, frame_id, T)))
                sent_fuzz[kind] += 1
        time.sleep(max(0.0, t0 + (i + 1) / 10.0 - time.monotonic()))
    elapsed = time.monotonic() - t0
    fuzz_images = sent_fuzz["image"]
    diag = harness.wait_idle(len(frames), timeout=30.0)
    assert node.alive(), node.stderr
    outputs = harness.outputs()
    late = [s for s in outputs if s >= frames[25].stamp_ns]
    print(
        f"\nfuzz: sent {sent_fuzz} in {elapsed:.1f} s; bad_message.total {diag['bad_message.total']}, "
        f"frames_in {diag['frames_in']}, depth {len(outputs)} ({len(late)} in the clean tail); {diag}"
    )
    assert int(diag["frames_in"]) <= len(frames) + fuzz_images
    assert harness.frames_accounted(diag), diag
    bad_topics = sum(int(v) for k, v in diag.items() if k.startswith("bad_message.topic."))
    assert int(diag["bad_message.total"]) == bad_topics
    assert int(diag["bad_message.total"]) > 0.5 * sum(sent_fuzz.values())
    # Refused: fuzzed messages, and good ones that a fuzzed message (an accepted CameraInfo of another size,
    # a pose that moved the clock on) made inconsistent.
    assert int(diag["bad_message.total"]) <= sum(sent_fuzz.values()) + 3 * len(frames)
    assert late, f"no depth after the fuzzing stopped: {diag}\n{node.stderr[-6000:]}"
    assert node.stop() == 0 and "Traceback" not in node.stderr
