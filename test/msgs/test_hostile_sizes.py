"""Hostile sizes: images, camera_infos and point clouds claiming absurd dimensions are refused
(``BadInputReason.TOO_LARGE``) before anything of that size is allocated.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from maskmvs_ros.msgs.camera_info import camera_info_from_K
from maskmvs_ros.msgs.errors import AdapterError, BadInputReason
from maskmvs_ros.msgs.flavours import make_header
from maskmvs_ros.msgs.frames import FrameDecoder
from maskmvs_ros.msgs.image import MAX_IMAGE_PIXELS, image_to_depth, image_to_rgb, make_image
from maskmvs_ros.msgs.pointcloud import pointcloud_to_xyz

HUGE = 100_000
ALLOC_LIMIT = 8 << 20  # bytes traced while refusing one message


def _refused(call, reason: BadInputReason = BadInputReason.TOO_LARGE) -> AdapterError:
    tracemalloc.start()
    try:
        with pytest.raises(AdapterError) as info:
            call()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.reason is reason, info.value
    assert peak < ALLOC_LIMIT, f"allocated {peak} bytes before refusing"
    return info.value


def test_default_limit_fits_4k() -> None:
    assert MAX_IMAGE_PIXELS >= 4096 * 2160


@pytest.mark.parametrize("encoding", ["rgb8", "mono8", "16UC1", "32FC1"])
def test_image_claiming_100000_squared_with_small_data_is_too_large(types, encoding) -> None:
    header = make_header(1, "cam", types)
    msg = make_image(types, header, HUGE, HUGE, encoding, HUGE * 3, np.zeros(64, np.uint8))
    read = image_to_rgb if encoding in ("rgb8", "mono8") else image_to_depth
    err = _refused(lambda: read(msg))
    assert "height=100000 width=100000" in str(err) and "max_image_pixels" in str(err)


def test_image_above_max_image_pixels_is_refused_even_with_all_its_data(types) -> None:
    header = make_header(1, "cam", types)
    msg = make_image(types, header, 480, 640, "mono8", 640, np.zeros(480 * 640, np.uint8))
    assert image_to_rgb(msg).shape == (480, 640, 3)
    _refused(lambda: image_to_rgb(msg, max_pixels=640 * 480 - 1))
    decoder = FrameDecoder(max_image_pixels=100_000)
    _refused(lambda: decoder.set_camera_info(camera_info_from_K(np.diag([500.0, 500.0, 1.0]), 640, 480, header, types)))


@pytest.mark.parametrize("field", ["size", "roi", "binning"])
def test_camera_info_with_huge_size_roi_or_binning_is_refused(types, field) -> None:
    header = make_header(1, "cam", types)
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    info = camera_info_from_K(K, 640, 480, header, types, D=[0.1, -0.05, 0.0, 0.0, 0.0])
    decoder = FrameDecoder()
    if field == "size":
        info.width, info.height = HUGE, HUGE  # would build 10^10-pixel undistortion maps
        _refused(lambda: decoder.set_camera_info(info))
    elif field == "roi":
        info.roi.width, info.roi.height, info.roi.x_offset = HUGE, HUGE, 2**31
        _refused(lambda: decoder.set_camera_info(info), BadInputReason.BAD_INTRINSICS)
    else:
        info.binning_x, info.binning_y = 2**32 - 1, 2**32 - 1
        _refused(lambda: decoder.set_camera_info(info), BadInputReason.ZERO_SIZE)
    assert not decoder.has_camera_info


def _cloud(types, height: int, width: int, point_step: int, row_step: int, data: np.ndarray):
    fields = [types.PointField(name=n, offset=o, datatype=7, count=1) for n, o in (("x", 0), ("y", 4), ("z", 8))]
    return types.PointCloud2(
        header=make_header(1, "cam", types),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=False,
        point_step=point_step,
        row_step=row_step,
        data=types.uint8_data(data),
        is_dense=False,
    )


@pytest.mark.parametrize("step", [0, 12])
def test_pointcloud_with_absurd_dimensions_is_refused(types, step) -> None:
    msg = _cloud(types, HUGE, HUGE, step, step * HUGE, np.zeros(64, np.uint8))
    _refused(lambda: pointcloud_to_xyz(msg), BadInputReason.TOO_LARGE)
    small = _cloud(types, 2, 3, 0, 0, np.zeros(64, np.uint8))  # zero point_step: every point read from byte 0
    _refused(lambda: pointcloud_to_xyz(small), BadInputReason.BAD_STEP)
