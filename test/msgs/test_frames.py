"""FrameDecoder: image + camera_info -> rectified RGB and K, pose messages -> world_T_cam,
on both message flavours.
"""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from maskmvs_ros.msgs.camera_info import camera_info_from_K, camera_info_to_intrinsics
from maskmvs_ros.msgs.errors import BadInputReason, CameraInfoAdapterError, ImageAdapterError, PoseAdapterError
from maskmvs_ros.msgs.flavours import make_header
from maskmvs_ros.msgs.frames import FrameDecoder, NoCameraInfoError, StampCheck, StampOrder, is_tracking_loss
from maskmvs_ros.msgs.image import image_from_numpy
from maskmvs_ros.msgs.pose import BODY_T_OPTICAL, PoseType, matrix_from_xyz_quat, pose_stamped_from_matrix
from maskmvs_ros.stream.params import validate_params

H, W = 24, 32
K = np.array([[30.0, 0.0, 15.5], [0.0, 29.0, 11.5], [0.0, 0.0, 1.0]])


def _rgb() -> np.ndarray:
    yy, xx = np.mgrid[0:H, 0:W]
    return np.stack([xx * 7, yy * 9, (xx * yy) % 256], axis=-1).astype(np.uint8)


def _info(types, D=(), model="plumb_bob", width=W, height=H, K_33=K):
    return camera_info_from_K(K_33, width, height, make_header(5, "cam", types), types, D=D, distortion_model=model)


def _image(types, array=None, encoding="rgb8"):
    return image_from_numpy(_rgb() if array is None else array, encoding, make_header(5, "cam", types), types)


def test_image_before_camera_info_is_refused(types) -> None:
    decoder = FrameDecoder()
    assert not decoder.has_camera_info and decoder.intrinsics is None
    with pytest.raises(NoCameraInfoError, match="before any usable CameraInfo") as info:
        decoder.decode_image(_image(types))
    assert isinstance(info.value, CameraInfoAdapterError)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8"])
def test_decodes_colour_image_with_its_K(types, encoding: str) -> None:
    decoder = FrameDecoder()
    decoder.set_camera_info(_info(types))
    rgb = _rgb()
    stored = rgb[..., ::-1].copy() if encoding == "bgr8" else rgb
    out, K_33 = decoder.decode_image(_image(types, stored, encoding))
    np.testing.assert_array_equal(out, rgb)
    assert out.flags.c_contiguous and out.dtype == np.uint8
    np.testing.assert_array_equal(K_33, K)


def test_size_mismatch_and_bad_image_are_adapter_errors(types) -> None:
    decoder = FrameDecoder()
    decoder.set_camera_info(_info(types, width=W + 2))
    with pytest.raises(CameraInfoAdapterError, match="width=32 differs") as info:
        decoder.decode_image(_image(types))
    assert info.value.reason is BadInputReason.SIZE_MISMATCH
    decoder.set_camera_info(_info(types))
    bad = _image(types)
    bad.encoding = "yuv422"
    with pytest.raises(ImageAdapterError) as info:
        decoder.decode_image(bad)
    assert info.value.reason is BadInputReason.UNKNOWN_ENCODING


def test_malformed_image_is_refused_for_what_it_is_before_the_size_check(types) -> None:
    decoder = FrameDecoder()
    decoder.set_camera_info(_info(types))
    empty = _image(types)
    empty.height = empty.width = empty.step = 0
    empty.data = types.uint8_data(np.zeros(0, np.uint8))
    with pytest.raises(ImageAdapterError) as info:  # not SIZE_MISMATCH: the image itself is bad
        decoder.decode_image(empty)
    assert info.value.reason is BadInputReason.ZERO_SIZE


def test_distorted_image_is_undistorted_and_maps_are_cached(types) -> None:
    D = (-0.2, 0.05, 0.001, -0.001, 0.0)
    decoder = FrameDecoder()
    intrinsics = decoder.set_camera_info(_info(types, D=D))
    np.testing.assert_array_equal(intrinsics.K_33, K)  # alpha=None keeps K
    out, K_33 = decoder.decode_image(_image(types))
    expected = cv2.undistort(_rgb(), K, np.asarray(D))
    # remap with fixed-point maps vs cv2.undistort: equal up to rounding in the interior
    inner = (slice(4, -4), slice(4, -4))
    assert np.abs(out[inner].astype(int) - expected[inner].astype(int)).max() <= 12
    assert not np.array_equal(out, _rgb())
    assert decoder.raw_intrinsics.has_distortion and not decoder.intrinsics.has_distortion
    first = decoder._current
    decoder.set_camera_info(_info(types, D=D))  # the same calibration again: no change
    assert decoder.camera_info_changes == 1
    decoder.set_camera_info(_info(types))  # another calibration...
    assert decoder._current is not first and decoder.camera_info_changes == 2
    decoder.set_camera_info(_info(types, D=D))  # ...and back: the cached maps are reused
    assert decoder._current is first and decoder.camera_info_changes == 3


def test_bad_camera_info_keeps_the_previous_one(types) -> None:
    decoder = FrameDecoder()
    decoder.set_camera_info(_info(types))
    with pytest.raises(CameraInfoAdapterError) as info:
        decoder.set_camera_info(_info(types, K_33=np.zeros((3, 3))))
    assert info.value.reason is BadInputReason.BAD_INTRINSICS
    assert decoder.camera_info_errors == 1 and decoder.camera_info_changes == 1
    _, K_33 = decoder.decode_image(_image(types))
    np.testing.assert_array_equal(K_33, K)


def test_binning_changes_size_and_K(types) -> None:
    msg = _info(
        types,
        width=2 * W,
        height=2 * H,
        K_33=np.diag([60.0, 58.0, 1.0]) + np.array([[0, 0, 31.5], [0, 0, 23.5], [0, 0, 0]]),
    )
    msg.binning_x = msg.binning_y = 2
    decoder = FrameDecoder()
    np.testing.assert_allclose(decoder.set_camera_info(msg).K_33, camera_info_to_intrinsics(msg).K_33)
    assert decoder.intrinsics.size_hw == (H, W)
    decoder.decode_image(_image(types))


def _world_T_child() -> np.ndarray:
    return matrix_from_xyz_quat((1.0, -2.0, 0.5), (0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)))


def test_decode_pose_with_extrinsic_and_body_frame(types) -> None:
    msg = pose_stamped_from_matrix(_world_T_child(), make_header(7, "map", types), types)
    np.testing.assert_allclose(FrameDecoder().decode_pose(msg), _world_T_child(), atol=1e-12)
    extrinsic = (0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0)
    decoder = FrameDecoder(camera_extrinsic=extrinsic, pose_is_body_frame=True)
    child_T_cam = np.eye(4)
    child_T_cam[:3, 3] = [0.1, 0.0, 0.2]
    np.testing.assert_allclose(decoder.decode_pose(msg), _world_T_child() @ child_T_cam @ BODY_T_OPTICAL, atol=1e-12)


def test_decoder_from_node_params(types) -> None:
    params = validate_params(
        {"pose_type": "odometry", "pose_is_body_frame": True, "camera_extrinsic": [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]}
    )
    decoder = FrameDecoder.from_params(params)
    assert decoder.pose_type is PoseType.ODOMETRY and decoder.body_to_optical
    np.testing.assert_allclose(decoder.child_T_cam[:3, 3], [0.0, 0.0, 1.0])
    zero = types.Vector3(x=0.0, y=0.0, z=0.0)
    cov = types.float64_data(np.zeros(36), fixed_size=True)
    pose = pose_stamped_from_matrix(_world_T_child(), make_header(0, "map", types), types).pose
    odom = types.Odometry(
        header=make_header(3, "odom", types),
        child_frame_id="base_link",
        pose=types.PoseWithCovariance(pose=pose, covariance=cov),
        twist=types.TwistWithCovariance(twist=types.Twist(linear=zero, angular=zero), covariance=cov),
    )
    np.testing.assert_allclose(
        decoder.decode_pose(odom), _world_T_child() @ decoder.child_T_cam @ BODY_T_OPTICAL, atol=1e-12
    )
    with pytest.raises(PoseAdapterError) as info:  # a PoseStamped is not an odometry message
        decoder.decode_pose(types.PoseStamped(header=make_header(0, "map", types), pose=pose))
    assert info.value.reason is BadInputReason.UNKNOWN_MESSAGE


def test_nonfinite_position_marks_tracking_loss_bad_quaternion_raises(types) -> None:
    header = make_header(7, "map", types)
    msg = pose_stamped_from_matrix(np.eye(4), header, types)
    msg.pose.position.x = float("nan")
    lost = FrameDecoder().decode_pose(msg)
    assert np.isnan(lost).all() and is_tracking_loss(lost) and not is_tracking_loss(np.eye(4))
    msg = pose_stamped_from_matrix(np.eye(4), header, types)
    msg.pose.orientation.w = 0.0
    with pytest.raises(PoseAdapterError) as info:
        FrameDecoder().decode_pose(msg)
    assert info.value.reason is BadInputReason.BAD_QUATERNION


def test_bad_pose_settings() -> None:
    with pytest.raises(PoseAdapterError, match="pose_type='imu'"):
        FrameDecoder(pose_type="imu")
    with pytest.raises(PoseAdapterError, match="camera_extrinsic"):
        FrameDecoder(camera_extrinsic=[1.0, 2.0])


def test_stamp_order_refuses_backwards_and_accepts_a_clock_reset() -> None:
    ms = 1_000_000
    images = StampOrder(max_gap_s=1.0, strict=True)
    assert images.check(5_000 * ms) is StampCheck.IN_ORDER and images.last_ns == 5_000 * ms
    assert images.check(5_000 * ms) is StampCheck.BACKWARDS  # strict: a repeated image stamp
    assert images.check(4_700 * ms) is StampCheck.BACKWARDS and images.last_ns == 5_000 * ms
    assert images.check(5_033 * ms) is StampCheck.IN_ORDER
    assert images.check(3_000 * ms) is StampCheck.CLOCK_RESET and images.last_ns == 3_000 * ms  # back > 1 s
    assert images.check(3_033 * ms) is StampCheck.IN_ORDER
    images.clear()
    assert images.last_ns is None and images.check(0) is StampCheck.IN_ORDER
    poses = StampOrder(max_gap_s=1.0, strict=False)
    assert poses.check(7) is StampCheck.IN_ORDER and poses.check(7) is StampCheck.IN_ORDER  # a corrected pose
    with pytest.raises(ValueError, match="max_gap_s=0"):
        StampOrder(max_gap_s=0)


def test_module_does_not_import_rclpy() -> None:
    code = "import sys, maskmvs_ros.msgs.frames; sys.exit('rclpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
