"""The issue-14 acceptance test over real DDS: a camera + SLAM stand-in in another process plays a 640x480 stream
at 15 Hz, each pose 50 ms after its image, into maskmvs_node with its default parameters: raw rgb8, JPEG on
image/compressed, and poses from /tf. Both processes use the shipped Fast DDS profile
(config/fastdds_large_images.xml, set in test/conftest.py): on the default 512 KB shared-memory segment a
921 KB image recycles the buffers of the small messages sent around it before they are read, and a reliable
reader then waits for the writer's next heartbeat (up to 3 s) for them; measured in the README.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import node_env
from rclpy.qos import QoSProfile, ReliabilityPolicy
from stream_publisher import save_frames

from maskmvs_ros.core.geometry.poses import scale_intrinsics
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.stream.pipeline import pairs_with

DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own domain (the Makefile or the caller sets it)
PUBLISHER = Path(__file__).with_name("stream_publisher.py")
CAMERA_HW = (480, 640)
# An orbit (about 0.25 m/s, looking at a point): the default baselines find neighbours from about the 5th frame.
STREAM = SyntheticConfig(
    width=CAMERA_HW[1], height=CAMERA_HW[0], frames=45, seed=3, trajectory="orbit", fps=15.0, low_texture_fraction=0.0
)
MODES = {"raw": {}, "compressed": {"image_transport": "compressed"}, "tf": {"pose_source": "tf", "world_frame": "map"}}


@pytest.fixture(scope="module")
def stream(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """The sequence file the publisher plays (rendered once) and its K (px)."""
    frames = list(generate_sequence(STREAM))
    path = tmp_path_factory.mktemp("stream") / "orbit_640x480.npz"
    save_frames(str(path), frames)
    return path, frames[0].K_33


def _publish(sequence: Path, *args: str) -> list[int]:
    """Run stream_publisher.py to the end; the image stamps it published."""
    env = node_env(DOMAIN)  # on the shipped Fast DDS profile (test/conftest.py)
    res = subprocess.run(
        [sys.executable, str(PUBLISHER), "--sequence", str(sequence), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _check_pairs(outputs, K_33) -> None:
    """Every depth map pairs with the colour image and has sibling camera_infos with its header, size and K."""
    for stamp, rec in outputs.items():
        shape = rec.depth_hw.shape
        assert rec.depth_header == rec.confidence_header and rec.depth_header[0] == stamp
        assert pairs_with(shape, CAMERA_HW), shape  # RTAB-Map / point_cloud_xyzrgb accept it
        for info in (rec.info, rec.confidence_info):
            assert (info.header.stamp.sec * 10**9 + info.header.stamp.nanosec, info.header.frame_id) == rec.depth_header
            assert (info.height, info.width) == shape
            np.testing.assert_allclose(
                np.asarray(info.k).reshape(3, 3), scale_intrinsics(K_33, CAMERA_HW, shape), atol=1e-9
            )


@pytest.mark.timeout(180)
@pytest.mark.parametrize("mode", list(MODES))
def test_slam_stream_gets_depth_for_nearly_every_frame(mode, stream, start_node, make_harness) -> None:
    """From the first depth map on (before it the camera has not moved a baseline), >= 90% of the frames not
    dropped as busy get depth, each with sibling camera_infos.
    """
    node = start_node(MODES[mode], DOMAIN)  # config/maskmvs.yaml: the defaults
    harness = make_harness(DOMAIN)
    harness.wait_for_node(node, inputs=[])
    stamps = _publish(
        stream[0],
        "--rate",
        "15",
        "--pose-delay",
        "0.05",
        "--transport",
        MODES[mode].get("image_transport", "raw"),
        "--pose-source",
        MODES[mode].get("pose_source", "topic"),
    )
    diag = harness.wait_idle(len(stamps))
    outputs = harness.outputs()
    busy = int(diag["dropped.busy"])  # only frames after the first job can be replaced by a newer one
    summary = {k: v for k, v in diag.items() if k.startswith(("frames", "dropped", "bad")) and v != "0"}
    assert outputs, summary
    after_first = [s for s in stamps if s >= min(outputs)]
    print(
        f"{mode}: {len(outputs)} depth maps of {len(stamps)} frames ({len(after_first)} from the first one on), "
        f"{busy} busy; {summary}"
    )
    assert int(diag["frames_in"]) == len(stamps), summary
    assert int(diag["dropped.no_pose"]) == 0 and int(diag["bad_message.total"]) == 0, summary
    assert len(after_first) >= len(stamps) - 10, "no depth for the first 10 frames"
    assert len(outputs) >= 0.9 * (len(after_first) - busy), summary
    _check_pairs(outputs, stream[1])
    assert node.stop() == 0 and "Traceback" not in node.stderr, node.stderr


@pytest.mark.timeout(120)
def test_pose_published_just_before_its_image_is_never_late(stream, start_node, make_harness, fast_params) -> None:
    """The issue's case: pose, camera_info, then the 640x480 image with the same stamp, back to back, reliable."""
    node = start_node(fast_params, DOMAIN)
    harness = make_harness(DOMAIN)
    harness.wait_for_node(node, inputs=[])
    stamps = _publish(stream[0], "--frames", "15", "--rate", "5", "--pose-delay", "-0.001")
    diag = harness.wait_idle(len(stamps))
    summary = {k: v for k, v in diag.items() if k.startswith(("frames", "dropped", "bad")) and v != "0"}
    assert int(diag["frames_in"]) == len(stamps) and int(diag["dropped.no_pose"]) == 0, summary
    assert int(diag["dropped.no_camera_info"]) == 0 and harness.outputs(), summary


@pytest.mark.timeout(90)
def test_best_effort_publisher_is_reported_as_incompatible(start_node, make_harness, fast_params, textured_frames):
    """The default input_qos is reliable: a best-effort-only camera does not match, and the node says how to fix it."""
    node = start_node(fast_params, DOMAIN)
    harness = make_harness(DOMAIN, reliable_qos=QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
    harness.wait_for_node(node, inputs=[])
    harness.play(textured_frames[:5], 10.0)
    assert harness.wait_until(lambda: "input_qos:=sensor_data" in node.stderr, 10.0), node.stderr
    assert int(harness.latest_diagnostics()["frames_in"]) == 0
