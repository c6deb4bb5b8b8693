"""CameraInfo -> intrinsics: K, binning/ROI (REP 104), scaling, undistortion."""

import cv2
import numpy as np
import pytest

from maskmvs_ros.msgs.camera_info import (
    DistortionModel,
    camera_info_from_K,
    camera_info_to_intrinsics,
    check_image_matches_info,
)
from maskmvs_ros.msgs.errors import BadInputReason, CameraInfoAdapterError
from maskmvs_ros.msgs.flavours import make_header, rosbags_types, stamp_ns
from maskmvs_ros.msgs.image import image_from_numpy

# The WGE100 example of REP 104: a 752x480 imager.
K_WGE_33 = np.array([[600.0, 0.0, 376.0], [0.0, 610.0, 240.0], [0.0, 0.0, 1.0]])


def _info(types, K_33=K_WGE_33, width=752, height=480, **kwargs):
    return camera_info_from_K(K_33, width, height, make_header(5, "cam", types), types, **kwargs)


def test_plain_camera_info_round_trips(types):
    intr = camera_info_to_intrinsics(_info(types))
    np.testing.assert_array_equal(intr.K_33, K_WGE_33)
    assert intr.size_hw == (480, 752)
    assert intr.model is DistortionModel.NONE and not intr.has_distortion


def test_camera_info_builder_fields(types):
    msg = _info(types, D=[0.1, -0.2, 0.0, 0.0, 0.01])
    np.testing.assert_array_equal(np.asarray(msg.p).reshape(3, 4), np.hstack([K_WGE_33, np.zeros((3, 1))]))
    np.testing.assert_array_equal(np.asarray(msg.r).reshape(3, 3), np.eye(3))
    assert list(msg.d) == [0.1, -0.2, 0.0, 0.0, 0.01] and msg.distortion_model == "plumb_bob"
    assert stamp_ns(msg.header) == 5


@pytest.mark.parametrize(
    ("binning", "roi", "expected_fx_fy_cx_cy", "expected_hw"),
    [
        # REP 104 use case 3: cropped 640x480 video mode
        (0, (56, 0, 640, 480), (600.0, 610.0, 320.0, 240.0), (480, 640)),
        # use case 5: the same, binned 2x2
        (2, (56, 0, 640, 480), (300.0, 305.0, 160.0, 120.0), (240, 320)),
        # use case 6: ROI 200x300 at (106, 70), binned 2x2
        (2, (106, 70, 200, 300), (300.0, 305.0, 135.0, 85.0), (150, 100)),
        # all-zero ROI is the full image
        (2, (0, 0, 0, 0), (300.0, 305.0, 188.0, 120.0), (240, 376)),
    ],
)
def test_binning_and_roi(types, binning, roi, expected_fx_fy_cx_cy, expected_hw):
    msg = _info(types)
    msg.binning_x = msg.binning_y = binning
    x, y, w, h = roi
    msg.roi = types.RegionOfInterest(x_offset=x, y_offset=y, width=w, height=h, do_rectify=False)
    intr = camera_info_to_intrinsics(msg)
    fx, fy, cx, cy = expected_fx_fy_cx_cy
    np.testing.assert_allclose(intr.K_33, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    assert intr.size_hw == expected_hw


def test_scaling_to_a_new_resolution(types):
    K_33 = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
    small = camera_info_to_intrinsics(_info(types, K_33, 640, 480)).scaled(320, 256)
    # sx = 0.5, sy = 256/480; cx' = (cx + 0.5) sx - 0.5
    np.testing.assert_allclose(
        small.K_33, [[250.0, 0.0, 159.75], [0.0, 500.0 * 256 / 480, 240.5 * 256 / 480 - 0.5], [0.0, 0.0, 1.0]]
    )
    assert small.size_hw == (256, 320)


def test_scaled_K_matches_cv2_resize():
    """A bright pixel block resized with INTER_AREA lands where the scaled K says."""
    from maskmvs_ros.msgs.camera_info import Intrinsics

    K_33 = np.array([[400.0, 0.0, 101.5], [0.0, 400.0, 77.5], [0.0, 0.0, 1.0]])
    intr = Intrinsics(K_33, np.zeros(0), DistortionModel.NONE, 204, 156)
    image = np.zeros((156, 204), np.float32)
    image[76:80, 100:104] = 1.0  # 4x4 block centred on the principal point (101.5, 77.5)
    small = cv2.resize(image, (51, 39), interpolation=cv2.INTER_AREA)
    ys, xs = np.nonzero(small)
    weights = small[ys, xs]
    centroid = (np.sum(xs * weights) / weights.sum(), np.sum(ys * weights) / weights.sum())
    scaled = intr.scaled(51, 39)
    assert centroid == pytest.approx((scaled.K_33[0, 2], scaled.K_33[1, 2]), abs=1e-6)


def _bad(call, reason, *fragments):
    with pytest.raises(CameraInfoAdapterError) as info:
        call()
    assert info.value.reason is reason
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))


def test_K_all_zeros(types):
    _bad(
        lambda: camera_info_to_intrinsics(_info(types, np.zeros((3, 3)))),
        BadInputReason.BAD_INTRINSICS,
        "CameraInfo.k",
        "all zeros",
    )


@pytest.mark.parametrize(
    ("row", "value", "fragment"), [(0, np.nan, "fx=nan"), (1, -610.0, "fy=-610.0"), (0, np.inf, "fx=inf")]
)
def test_bad_focal_length(types, row, value, fragment):
    K_33 = K_WGE_33.copy()
    K_33[row, row] = value
    _bad(lambda: camera_info_to_intrinsics(_info(types, K_33)), BadInputReason.BAD_INTRINSICS, fragment)


def test_zero_size_camera_info(types):
    _bad(lambda: camera_info_to_intrinsics(_info(types, width=0)), BadInputReason.ZERO_SIZE, "width=0")


def test_roi_outside_image(types):
    msg = _info(types)
    msg.roi = types.RegionOfInterest(x_offset=700, y_offset=0, width=100, height=480, do_rectify=False)
    _bad(lambda: camera_info_to_intrinsics(msg), BadInputReason.BAD_INTRINSICS, "x_offset=700", "width=100")


def test_unsupported_distortion(types):
    _bad(
        lambda: camera_info_to_intrinsics(_info(types, D=[0.1, 0, 0, 0, 0], distortion_model="kannala")),
        BadInputReason.UNSUPPORTED_DISTORTION,
        "distortion_model='kannala'",
    )
    _bad(
        lambda: camera_info_to_intrinsics(_info(types, D=[0.1, 0, 0], distortion_model="equidistant")),
        BadInputReason.UNSUPPORTED_DISTORTION,
        "len=3",
    )
    # an unknown model with all-zero D is just an undistorted camera
    assert (
        camera_info_to_intrinsics(_info(types, D=[0.0] * 5, distortion_model="kannala")).model is DistortionModel.NONE
    )


def test_image_size_must_match_camera_info(types):
    intr = camera_info_to_intrinsics(_info(types))
    image = image_from_numpy(np.zeros((480, 640, 3), np.uint8), "rgb8", make_header(0, "cam", types), types)
    _bad(
        lambda: check_image_matches_info(image, intr), BadInputReason.SIZE_MISMATCH, "height=480 width=640", "width=752"
    )
    check_image_matches_info(image, camera_info_to_intrinsics(_info(types, width=640)))


def test_rectified_uses_P(types):
    msg = _info(types, D=[0.1, 0, 0, 0, 0])
    P_34 = np.hstack([K_WGE_33 * [[0.5], [0.5], [1.0]], np.zeros((3, 1))])
    msg.p = types.float64_data(P_34, fixed_size=True)
    intr = camera_info_to_intrinsics(msg, rectified=True)
    np.testing.assert_allclose(intr.K_33, P_34[:, :3])
    assert not intr.has_distortion


# --- undistortion of a synthetic distorted checkerboard -------------------------------------

W, H, SQUARE, PATTERN = 320, 240, 24, (11, 7)
K_33 = np.array([[230.0, 0.0, 161.0], [0.0, 230.0, 118.0], [0.0, 0.0, 1.0]])


def _checkerboard() -> np.ndarray:
    scale = 4
    ys, xs = np.mgrid[0 : H * scale, 0 : W * scale] / scale
    x0, y0 = (W - 12 * SQUARE) / 2, (H - 8 * SQUARE) / 2
    on_board = (xs >= x0) & (xs < x0 + 12 * SQUARE) & (ys >= y0) & (ys < y0 + 8 * SQUARE)
    parity = (np.floor((xs - x0) / SQUARE) + np.floor((ys - y0) / SQUARE)) % 2
    big = np.where(on_board & (parity == 1), 0.0, 255.0).astype(np.float32)
    return cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA).astype(np.uint8)


def _distort(image: np.ndarray, model: str, D: np.ndarray) -> np.ndarray:
    """Render what a camera with distortion D would see (via the inverse model)."""
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    pixels = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
    if model == "equidistant":
        ideal = cv2.fisheye.undistortPoints(pixels, K_33, D.reshape(4, 1), P=K_33)
    else:
        ideal = cv2.undistortPoints(pixels, K_33, D, P=K_33)
    map_xy = ideal.reshape(H, W, 2).astype(np.float32)
    return cv2.remap(image, map_xy[..., 0], map_xy[..., 1], cv2.INTER_LINEAR, borderValue=255)


def _line_residual_px(image: np.ndarray) -> float:
    found, corners = cv2.findChessboardCorners(image, PATTERN)
    assert found, "checkerboard not found"
    corners = cv2.cornerSubPix(
        image, corners, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    )
    grid = corners.reshape(PATTERN[1], PATTERN[0], 2)
    residuals = []
    for line in list(grid) + list(grid.transpose(1, 0, 2)):
        centred = line - line.mean(axis=0)
        residuals.append(np.linalg.svd(centred, compute_uv=False)[-1] / np.sqrt(len(line)))
    return float(np.sqrt(np.mean(np.square(residuals))))


@pytest.mark.parametrize(
    ("model", "D"),
    [
        ("plumb_bob", [-0.32, 0.12, 0.001, -0.001, -0.02]),
        ("rational_polynomial", [-0.30, 0.10, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0]),
        ("equidistant", [-0.12, 0.03, -0.01, 0.002]),
    ],
)
def test_undistortion_straightens_checkerboard_lines(types, model, D):
    D = np.asarray(D)
    straight = _checkerboard()
    distorted = _distort(straight, model, D)
    intr = camera_info_to_intrinsics(_info(types, K_33, W, H, D=D, distortion_model=model))
    assert intr.has_distortion and intr.model.value == model
    undistorter = intr.undistorter()
    undistorted = undistorter(distorted)
    before, after = _line_residual_px(distorted), _line_residual_px(undistorted)
    assert before > 0.8, before
    assert after < 0.15 and after < before / 10, (before, after)
    np.testing.assert_array_equal(undistorter.intrinsics.K_33, K_33)
    assert not undistorter.intrinsics.has_distortion


def test_undistorter_with_alpha_gives_new_K_and_identity_without_distortion(types):
    intr = camera_info_to_intrinsics(_info(types, K_33, W, H, D=[-0.32, 0.12, 0, 0, 0]))
    valid_only, keep_all = intr.undistorter(alpha=0.0), intr.undistorter(alpha=1.0)
    assert keep_all.intrinsics.K_33[0, 0] < valid_only.intrinsics.K_33[0, 0]  # alpha=1 zooms out further
    assert valid_only(np.full((H, W), 200, np.uint8)).min() == 200  # no black border
    assert keep_all(np.full((H, W), 200, np.uint8)).min() == 0  # black border
    plain = camera_info_to_intrinsics(_info(types, K_33, W, H)).undistorter()
    image = np.zeros((H, W, 3), np.uint8)
    assert plain(image) is image


def test_rosbags_cdr_round_trip_of_camera_info():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = rosbags_types(store)
    msg = _info(types, D=[0.1, -0.05, 0.0, 0.0, 0.0])
    msg.binning_x = msg.binning_y = 2
    back = store.deserialize_cdr(store.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)
    intr = camera_info_to_intrinsics(back)
    np.testing.assert_allclose(intr.K_33, [[300, 0, 188], [0, 305, 120], [0, 0, 1]])
    np.testing.assert_array_equal(intr.D, [0.1, -0.05, 0.0, 0.0, 0.0])
