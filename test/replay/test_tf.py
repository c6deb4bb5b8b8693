"""TfBuffer (chains, interpolation, refusals, readiness) and --pose-from-tf replays, which must
match PoseStamped replays of the same trajectory.
"""

from __future__ import annotations

import numpy as np
import pytest
from replay_helpers import TS, depth_by_stamp, frame_messages, read_rosbags, write_rosbag2

from maskmvs_ros.errors import BagError
from maskmvs_ros.msgs.flavours import make_header, rosbags_types
from maskmvs_ros.msgs.pose import BODY_T_OPTICAL, matrix_from_xyz_quat, transform_stamped_from_matrix
from maskmvs_ros.msgs.tf_buffer import TF_MSGTYPE, TfBuffer, TfRefusal
from maskmvs_ros.replay.harness import ReplayHarness, ReplayOptions
from maskmvs_ros.stream.pipeline import DropReason
from maskmvs_ros.stream.pose_buffer import PoseRefusal, interpolate_pose

MS = 1_000_000
TYPES = rosbags_types(TS)


def _pose(x: float, yaw: float = 0.0) -> np.ndarray:
    return matrix_from_xyz_quat((x, 0.5 * x, 1.0), (0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)))


BASE_T_CAM = matrix_from_xyz_quat((0.1, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0)) @ BODY_T_OPTICAL
WORLD_T_ODOM = _pose(2.0, 0.3)


@pytest.fixture
def tf() -> TfBuffer:
    """World -(static)-> odom -(dynamic, 0 / 100 / 200 ms)-> base_link -(static)-> cam."""
    tf = TfBuffer(max_dt_s=0.06)
    tf.add_transform("world", "odom", 0, WORLD_T_ODOM, static=True)
    tf.add_transform("/base_link", "cam", 0, BASE_T_CAM, static=True)  # leading slash ignored
    for k in range(3):
        tf.add_transform("odom", "base_link", k * 100 * MS, _pose(0.1 * k, 0.2 * k))
    return tf


def test_chain_composes_static_and_dynamic_edges(tf) -> None:
    found = tf.lookup("world", "cam", 100 * MS)
    assert found.ok and found.refusal is None
    np.testing.assert_allclose(found.target_T_source, WORLD_T_ODOM @ _pose(0.1, 0.2) @ BASE_T_CAM, atol=1e-12)
    back = tf.lookup("/cam", "world", 100 * MS)  # the other direction is the inverse
    np.testing.assert_allclose(back.target_T_source, np.linalg.inv(found.target_T_source), atol=1e-12)
    sibling = tf.lookup("base_link", "cam", 12345)  # static-only chain: any stamp
    np.testing.assert_allclose(sibling.target_T_source, BASE_T_CAM, atol=1e-12)


def test_dynamic_edge_interpolates_or_takes_the_nearest_within_max_dt(tf) -> None:
    mid = tf.lookup("odom", "base_link", 145 * MS).target_T_source  # bracketing samples 45 / 55 ms away
    np.testing.assert_allclose(mid, interpolate_pose(_pose(0.1, 0.2), _pose(0.2, 0.4), 0.45), atol=1e-12)
    tf.add_transform("odom", "base_link", 400 * MS, _pose(0.4))
    near = tf.lookup("odom", "base_link", 250 * MS).target_T_source  # 50 ms to one side, 150 ms to the other
    np.testing.assert_allclose(near, _pose(0.2, 0.4), atol=1e-12)
    assert tf.lookup("world", "cam", 300 * MS).refusal is PoseRefusal.GAP
    assert tf.lookup("world", "cam", 500 * MS).refusal is PoseRefusal.TOO_NEW
    assert tf.lookup("world", "cam", -100 * MS).refusal is PoseRefusal.TOO_OLD


def test_unknown_and_disconnected_frames(tf) -> None:
    assert tf.lookup("map", "cam", 0).refusal is TfRefusal.UNKNOWN_FRAME
    tf.add_transform("map", "gps", 0, np.eye(4), static=True)
    assert tf.lookup("map", "cam", 0).refusal is TfRefusal.NOT_CONNECTED
    assert not tf.ready("map", "cam", 0)
    tf.add_transform("gps", "map", 0, np.eye(4), static=True)
    assert tf.lookup("map", "gps", 0).refusal is TfRefusal.CYCLE


def test_ready_once_every_dynamic_edge_reaches_the_stamp(tf) -> None:
    assert tf.ready("world", "cam", 200 * MS) and not tf.ready("world", "cam", 201 * MS)
    assert tf.ready("base_link", "cam", 10**12)  # static only
    tf.add_transform("odom", "base_link", 300 * MS, _pose(0.3))
    assert tf.ready("world", "cam", 250 * MS)


def test_reparenting_and_bad_transforms(tf) -> None:
    tf.add_transform("world", "base_link", 0, _pose(5.0))  # base_link now hangs off world, old samples gone
    np.testing.assert_allclose(tf.lookup("world", "cam", 0).target_T_source, _pose(5.0) @ BASE_T_CAM, atol=1e-12)
    assert tf.lookup("world", "cam", 100 * MS).refusal is PoseRefusal.TOO_NEW
    good = transform_stamped_from_matrix(_pose(1.0), make_header(0, "world", TYPES), "x", TYPES)
    bad = transform_stamped_from_matrix(_pose(1.0), make_header(0, "world", TYPES), "y", TYPES)
    bad.transform.translation.x = float("nan")
    selfloop = transform_stamped_from_matrix(_pose(1.0), make_header(0, "z", TYPES), "z", TYPES)
    msg = TS.types[TF_MSGTYPE](transforms=[good, bad, selfloop])
    assert tf.add_message(msg) == 1 and tf.errors == 2
    assert "x" in tf.frames and "y" not in tf.frames


def _tf_bag(path, frames, offset_ns: int = 0):
    """/tf (world -> odom static, odom -> base_link dynamic) + /tf_static (base_link -> optical frame),
    images and camera_info of ``frames``; no pose topic.
    """
    messages = [m for m in frame_messages(frames) if m[0] != "/camera/pose"]
    t0 = frames[0].stamp_ns
    static = TS.types[TF_MSGTYPE](
        transforms=[
            transform_stamped_from_matrix(WORLD_T_ODOM, make_header(t0, "world", TYPES), "odom", TYPES),
            transform_stamped_from_matrix(
                BASE_T_CAM, make_header(t0, "base_link", TYPES), "camera_optical_frame", TYPES
            ),
        ]
    )
    tf_messages = [("/tf_static", t0, TF_MSGTYPE, static)]
    for f in frames:
        odom_T_base = np.linalg.inv(WORLD_T_ODOM) @ f.world_T_cam @ np.linalg.inv(BASE_T_CAM)
        t = f.stamp_ns + offset_ns
        ts = transform_stamped_from_matrix(odom_T_base, make_header(t, "odom", TYPES), "base_link", TYPES)
        tf_messages.append(("/tf", t, TF_MSGTYPE, TS.types[TF_MSGTYPE](transforms=[ts])))
    return write_rosbag2(path, sorted(tf_messages + messages, key=lambda m: m[1]), "mcap")


def test_tf_poses_give_the_pose_stamped_result(frames, seq_bag, params, tmp_path) -> None:
    src = _tf_bag(tmp_path / "tf", frames)
    tf_result = ReplayHarness(params, ReplayOptions(pose_from_tf="world")).run(src, tmp_path / "from_tf")
    pose_result = ReplayHarness(params).run(seq_bag, tmp_path / "from_pose")
    assert tf_result.frames_out == pose_result.frames_out >= 5
    assert tf_result.drop_details == pose_result.drop_details
    got, want = depth_by_stamp(read_rosbags(tmp_path / "from_tf")), depth_by_stamp(read_rosbags(tmp_path / "from_pose"))
    assert sorted(got) == sorted(want)
    for stamp in want:  # poses agree to ~1e-15 m, so at most a tie between planes can flip
        assert np.mean(np.isclose(got[stamp], want[stamp], rtol=1e-5)) > 0.99


def test_tf_with_an_unknown_world_frame_drops_with_the_reason(frames, params, tmp_path) -> None:
    src = _tf_bag(tmp_path / "tf", frames[:3])
    result = ReplayHarness(params, ReplayOptions(pose_from_tf="map")).run(src, tmp_path / "out")
    assert result.frames_out == 0 and result.drops == {DropReason.NO_POSE: 3}
    assert result.drop_details == {f"no_pose/{TfRefusal.UNKNOWN_FRAME.value}": 3}


def test_pose_from_tf_needs_tf_topics(seq_bag, params, tmp_path) -> None:
    with pytest.raises(BagError, match=r"neither '/tf' nor '/tf_static'.*/camera/pose"):
        ReplayHarness(params, ReplayOptions(pose_from_tf="world")).run(seq_bag, tmp_path / "out")
    assert not (tmp_path / "out").exists()
