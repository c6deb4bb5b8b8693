"""Pose messages -> camera-to-world matrices, on both message flavours."""

import warnings

import cv2
import numpy as np
import pytest

from maskmvs_ros.msgs.errors import BadInputReason, PoseAdapterError, QuaternionNormWarning
from maskmvs_ros.msgs.flavours import make_header, rosbags_types, stamp_ns
from maskmvs_ros.msgs.pose import (
    BODY_T_OPTICAL,
    PoseType,
    detect_pose_type,
    matrix_to_quaternion,
    pose_stamped_from_matrix,
    pose_to_matrix,
    quaternion_to_matrix,
    transform_stamped_from_matrix,
)

XYZ = (1.0, -2.0, 0.5)
# 90 degrees about +z: (x, y, z, w) = (0, 0, sin 45, cos 45)
Q_XYZW = (0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5))
WORLD_T_CHILD = np.array([[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, -2.0], [0.0, 0.0, 1.0, 0.5], [0, 0, 0, 1.0]])


def _pose(types, xyz, q):
    return types.Pose(
        position=types.Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
        orientation=types.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def _message(types, kind: PoseType, xyz=XYZ, q=Q_XYZW):
    header = make_header(10, "map", types)
    covariance = types.float64_data(np.zeros(36), fixed_size=True)
    if kind is PoseType.POSE_STAMPED:
        return types.PoseStamped(header=header, pose=_pose(types, xyz, q))
    if kind is PoseType.POSE_WITH_COVARIANCE:
        return types.PoseWithCovarianceStamped(
            header=header, pose=types.PoseWithCovariance(pose=_pose(types, xyz, q), covariance=covariance)
        )
    if kind is PoseType.ODOMETRY:
        zero = types.Vector3(x=0.0, y=0.0, z=0.0)
        twist = types.TwistWithCovariance(twist=types.Twist(linear=zero, angular=zero), covariance=covariance)
        return types.Odometry(
            header=header,
            child_frame_id="base_link",
            pose=types.PoseWithCovariance(pose=_pose(types, xyz, q), covariance=covariance),
            twist=twist,
        )
    transform = types.Transform(
        translation=types.Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
        rotation=types.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )
    return types.TransformStamped(header=header, child_frame_id="camera", transform=transform)


@pytest.mark.parametrize("kind", list(PoseType))
def test_every_pose_message_becomes_world_T_cam(types, kind):
    msg = _message(types, kind)
    assert detect_pose_type(msg) is kind
    np.testing.assert_allclose(pose_to_matrix(msg), WORLD_T_CHILD, atol=1e-12)
    np.testing.assert_allclose(pose_to_matrix(msg, kind=kind), WORLD_T_CHILD, atol=1e-12)


@pytest.mark.parametrize("kind", list(PoseType))
def test_static_extrinsic_is_applied_on_the_right(types, kind):
    rotvec = np.array([0.1, -0.2, 0.3])
    child_T_cam = np.eye(4)
    child_T_cam[:3, :3] = cv2.Rodrigues(rotvec)[0]
    child_T_cam[:3, 3] = [0.05, 0.0, -0.02]
    xyz_quat = np.concatenate([child_T_cam[:3, 3], matrix_to_quaternion(child_T_cam[:3, :3])])
    msg = _message(types, kind)
    expected = WORLD_T_CHILD @ child_T_cam
    np.testing.assert_allclose(pose_to_matrix(msg, extrinsic=xyz_quat), expected, atol=1e-12)
    np.testing.assert_allclose(pose_to_matrix(msg, extrinsic=child_T_cam), expected, atol=1e-12)


def test_body_frame_to_optical_frame(types):
    msg = _message(types, PoseType.POSE_STAMPED, xyz=(0, 0, 0), q=(0, 0, 0, 1))
    world_T_cam = pose_to_matrix(msg, body_to_optical=True)
    # optical z (forward) = body x, optical x (right) = body -y, optical y (down) = body -z
    np.testing.assert_array_equal(world_T_cam[:3, 2], [1, 0, 0])
    np.testing.assert_array_equal(world_T_cam[:3, 0], [0, -1, 0])
    np.testing.assert_array_equal(world_T_cam[:3, 1], [0, 0, -1])
    extrinsic = np.eye(4)
    extrinsic[:3, 3] = [0.2, 0.0, 0.1]
    both = pose_to_matrix(msg, extrinsic=extrinsic, body_to_optical=True)
    np.testing.assert_array_equal(both, extrinsic @ BODY_T_OPTICAL)


def test_pose_stamped_and_transform_builders_round_trip(types):
    rng = np.random.default_rng(3)
    for _ in range(20):
        world_T_cam = np.eye(4)
        world_T_cam[:3, :3] = cv2.Rodrigues(rng.normal(size=3) * 1.5)[0]
        world_T_cam[:3, 3] = rng.normal(size=3)
        header = make_header(77, "world", types)
        pose_msg = pose_stamped_from_matrix(world_T_cam, header, types)
        tf_msg = transform_stamped_from_matrix(world_T_cam, header, "cam", types)
        np.testing.assert_allclose(pose_to_matrix(pose_msg), world_T_cam, atol=1e-12)
        np.testing.assert_allclose(pose_to_matrix(tf_msg), world_T_cam, atol=1e-12)
        assert stamp_ns(pose_msg.header) == 77 and tf_msg.child_frame_id == "cam"


@pytest.mark.parametrize(
    "angle_axis",
    [(np.pi, [1, 0, 0]), (np.pi, [0, 1, 0]), (np.pi, [0, 0, 1]), (np.pi * 0.999, [1, 1, 0]), (1e-9, [0, 0, 1])],
)
def test_matrix_to_quaternion_every_branch(angle_axis):
    angle, axis = angle_axis
    R_33 = cv2.Rodrigues(angle * np.asarray(axis, float) / np.linalg.norm(axis))[0]
    q_xyzw = matrix_to_quaternion(R_33)
    assert q_xyzw[3] >= 0 and np.linalg.norm(q_xyzw) == pytest.approx(1.0)
    np.testing.assert_allclose(quaternion_to_matrix(q_xyzw), R_33, atol=1e-9)


def _bad(call, reason, *fragments):
    with pytest.raises(PoseAdapterError) as info:
        call()
    assert info.value.reason is reason
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))


@pytest.mark.parametrize("kind", list(PoseType))
def test_non_finite_position(types, kind):
    msg = _message(types, kind, xyz=(np.nan, 0.0, 1.0))
    field = "transform.translation" if kind is PoseType.TRANSFORM else "position"
    _bad(lambda: pose_to_matrix(msg), BadInputReason.NONFINITE_POSE, field, "[nan, 0.0, 1.0]")


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (np.nan, 0.0, 0.0, 1.0), (0.0, np.inf, 0.0, 1.0)])
def test_bad_quaternion(types, q):
    msg = _message(types, PoseType.POSE_STAMPED, q=q)
    _bad(lambda: pose_to_matrix(msg), BadInputReason.BAD_QUATERNION, "pose.orientation", str(list(q)))


def test_quaternion_off_unit_norm_is_normalised_with_warning(types):
    msg = _message(types, PoseType.ODOMETRY, q=tuple(2.0 * np.asarray(Q_XYZW)))
    with pytest.warns(QuaternionNormWarning, match="norm 2.000000"):
        world_T_cam = pose_to_matrix(msg)
    np.testing.assert_allclose(world_T_cam, WORLD_T_CHILD, atol=1e-12)
    slightly_off = _message(types, PoseType.ODOMETRY, q=tuple((1.0 + 5e-4) * np.asarray(Q_XYZW)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_allclose(pose_to_matrix(slightly_off), WORLD_T_CHILD, atol=1e-12)


def test_bad_extrinsic_and_non_pose_message(types):
    msg = _message(types, PoseType.POSE_STAMPED)
    _bad(
        lambda: pose_to_matrix(msg, extrinsic=[0, 0, 0, 0, 0, 0, 0]),
        BadInputReason.BAD_QUATERNION,
        "extrinsic quaternion",
    )
    _bad(lambda: pose_to_matrix(msg, extrinsic=np.eye(3)), BadInputReason.BAD_ARRAY, "extrinsic shape=(3, 3)")
    header = make_header(0, "map", types)
    _bad(lambda: pose_to_matrix(header), BadInputReason.UNKNOWN_MESSAGE, "not a pose message")
    _bad(
        lambda: pose_stamped_from_matrix(np.full((4, 4), np.nan), header, types),
        BadInputReason.NONFINITE_POSE,
        "world_T_cam",
    )


def test_rosbags_cdr_round_trip_of_pose_stamped():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = rosbags_types(store)
    msg = pose_stamped_from_matrix(WORLD_T_CHILD, make_header(2_000_000_001, "map", types), types)
    back = store.deserialize_cdr(store.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)
    np.testing.assert_allclose(pose_to_matrix(back), WORLD_T_CHILD, atol=1e-12)
    assert stamp_ns(back.header) == 2_000_000_001 and back.header.frame_id == "map"
