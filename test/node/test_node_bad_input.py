"""Malformed messages interleaved with good frames: counted by kind, skipped, and the node keeps going."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from sensor_msgs.msg import Image

from maskmvs_ros.core.metrics import compute_metrics
from maskmvs_ros.msgs import camera_info_from_K, image_from_numpy, make_header, pose_stamped_from_matrix, rclpy_types

DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own domain (the Makefile or the caller sets it)
T = rclpy_types()
MS = 1_000_000


def _raw_image(header, height, width, encoding, step, data: bytes) -> Image:
    msg = Image(header=header, height=height, width=width, encoding=encoding, step=step)
    msg.data = data
    return msg


def _bad_messages(harness, frames, i):
    """(frame index, kind, publish callable) for every malformed kind; the first one resets tracking."""
    f = frames[i]
    h, w = f.image_hw3.shape[:2]
    between = f.stamp_ns + 50 * MS
    hdr = make_header(between, harness.frame_id, T)

    def pose(stamp, world_T_cam=None, q=None, xyz=None):
        msg = pose_stamped_from_matrix(
            f.world_T_cam if world_T_cam is None else world_T_cam, make_header(stamp, "map", T), T
        )
        if q is not None:
            msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = q
        if xyz is not None:
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = xyz
        harness.pub_pose.publish(msg)

    far = f.world_T_cam.copy()
    far[0, 3] += 100.0  # would be a tracking jump if it were stored
    zero_K_info = camera_info_from_K(f.K_33, w, h, hdr, T)
    zero_K_info.k = np.zeros(9)
    return [
        ("nonfinite_pose", lambda: pose(between, xyz=(float("nan"), 0.0, 0.0))),
        (
            "unknown_encoding",
            lambda: harness.pub_image.publish(_raw_image(hdr, h, w, "yuv_weird", 2 * w, bytes(2 * w * h))),
        ),
        ("truncated_data", lambda: harness.pub_image.publish(_raw_image(hdr, h, w, "rgb8", 3 * w, bytes(1000)))),
        ("zero_size", lambda: harness.pub_image.publish(_raw_image(hdr, 0, 0, "rgb8", 0, b""))),
        (
            "size_mismatch",
            lambda: harness.pub_image.publish(
                image_from_numpy(np.ascontiguousarray(f.image_hw3[::2, ::2]), "rgb8", hdr, T)
            ),
        ),
        ("bad_quaternion", lambda: pose(between, q=(0.0, 0.0, 0.0, 0.0))),
        ("bad_intrinsics", lambda: harness.pub_info.publish(zero_K_info)),
        (
            "stamp_backwards",
            lambda: harness.pub_image.publish(  # an image older than the last one
                image_from_numpy(f.image_hw3, "rgb8", make_header(f.stamp_ns - 300 * MS, harness.frame_id, T), T)
            ),
        ),
        ("stamp_backwards", lambda: pose(f.stamp_ns - 300 * MS, world_T_cam=far)),  # a pose older than the last one
    ]


@pytest.mark.timeout(150)
def test_malformed_messages_are_counted_and_skipped(start_node, make_harness, fast_params, textured_frames):
    frames = textured_frames
    node = start_node(fast_params, DOMAIN)
    harness = make_harness(DOMAIN)
    harness.wait_for_node(node)
    nan_at, others_from = 6, 12  # tracking loss first, so keyframes are rebuilt while the rest arrive
    bad_kinds: list[str] = []
    last_bad_stamp = 0
    t0 = time.monotonic()
    for i, frame in enumerate(frames):
        harness.publish_frame(frame)
        bad = _bad_messages(harness, frames, i)
        if i == nan_at or others_from <= i < others_from + len(bad) - 1:
            kind, publish = bad[0] if i == nan_at else bad[1 + i - others_from]
            publish()
            bad_kinds.append(kind)
            last_bad_stamp = frame.stamp_ns
        time.sleep(max(0.0, t0 + (i + 1) / 10.0 - time.monotonic()))
    assert len(bad_kinds) == 9
    diag = harness.wait_idle(len(frames) + 5)
    assert node.alive(), node.stderr

    for kind in set(bad_kinds):
        assert int(diag[f"bad_message.{kind}"]) == bad_kinds.count(kind), (kind, diag)
    assert int(diag["bad_message.total"]) == 9
    assert int(diag["bad_message.topic.image"]) == 5
    assert int(diag["bad_message.topic.pose"]) == 3
    assert int(diag["bad_message.topic.camera_info"]) == 1
    assert int(diag["dropped.bad_message"]) == 5
    assert int(diag["frames_in"]) == len(frames) + 5
    assert int(diag["tracking_losses"]) == 1  # the NaN pose only: the far backwards pose was refused
    assert int(diag["keyframe_resets"]) == 1
    assert harness.frames_accounted(diag), diag

    outputs = harness.outputs()
    by_stamp = {f.stamp_ns: f for f in frames}
    assert set(outputs) <= set(by_stamp), "depth for a malformed image was published"
    after = {s: r for s, r in outputs.items() if s > last_bad_stamp}
    assert len(after) >= 3, f"{len(after)} depth maps after the last malformed message; {diag}"
    l1_pred, l1_const = [], []
    for stamp, rec in after.items():
        assert rec.depth_header == (stamp, harness.frame_id)
        gt = harness.gt_at(by_stamp[stamp].depth_hw, rec.depth_hw.shape)
        l1_pred.append(compute_metrics(rec.depth_hw, gt).l1_rel)
        l1_const.append(compute_metrics(np.full(gt.shape, np.nanmedian(gt), np.float32), gt).l1_rel)
    print(
        f"after bad input: {len(after)} depth maps, L1-rel {np.mean(l1_pred):.3f} vs constant {np.mean(l1_const):.3f}"
    )
    assert np.mean(l1_pred) < 0.75 * np.mean(l1_const)
    log = node.stderr
    for kind in set(bad_kinds):
        assert f"({kind})" in log, f"no warning for {kind}"
    assert node.stop() == 0 and "Traceback" not in node.stderr
