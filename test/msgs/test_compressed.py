"""CompressedImage decoding: JPEG / PNG colour and image_transport's compressedDepth (both encodings), at 640x480."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from maskmvs_ros.msgs import (
    BadInputReason,
    ImageAdapterError,
    compressed_depth_from_depth,
    compressed_depth_to_depth,
    compressed_from_rgb,
    compressed_to_rgb,
    is_compressed,
    make_header,
    rosbags_types,
)

T = rosbags_types()
HEADER = make_header(1_000_000_000, "cam", T)


@pytest.fixture(scope="module")
def rgb_hw3() -> np.ndarray:
    rng = np.random.default_rng(0)
    smooth = cv2.GaussianBlur(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8), (0, 0), 3)
    return np.ascontiguousarray(smooth)


def test_png_is_lossless_and_jpeg_close(rgb_hw3) -> None:
    png = compressed_from_rgb(rgb_hw3, HEADER, T, "png")
    assert is_compressed(png) and png.format == "rgb8; png compressed bgr8"
    np.testing.assert_array_equal(compressed_to_rgb(png), rgb_hw3)  # channel order kept
    jpeg = compressed_to_rgb(compressed_from_rgb(rgb_hw3, HEADER, T, "jpeg", 90))
    assert jpeg.shape == (480, 640, 3) and np.abs(jpeg.astype(int) - rgb_hw3).mean() < 3.0


def test_compressed_depth_16uc1_round_trip() -> None:
    depth_hw = np.linspace(0.3, 8.0, 480 * 640, dtype=np.float32).reshape(480, 640)
    depth_hw[:10] = np.nan
    got = compressed_depth_to_depth(compressed_depth_from_depth(depth_hw, HEADER, T))
    assert np.isnan(got[:10]).all()
    np.testing.assert_allclose(got[10:], depth_hw[10:], atol=5e-4)


def test_compressed_depth_32fc1_inverse_quantisation() -> None:
    """image_transport's 32FC1 layout: q = A / depth + B as a 16-bit PNG, 0 invalid."""
    quant_a, quant_b = 100.0, 0.0  # q = 100 / depth
    q_hw = np.full((480, 640), 50, np.uint16)  # 2 m
    q_hw[0, 0] = 0
    ok, png = cv2.imencode(".png", q_hw)
    data = np.concatenate([np.frombuffer(struct.pack("<iff", 0, quant_a, quant_b), np.uint8), png.reshape(-1)])
    msg = T.CompressedImage(header=HEADER, format="32FC1; compressedDepth png", data=data)
    got = compressed_depth_to_depth(msg)
    assert np.isnan(got[0, 0]) and np.allclose(got.reshape(-1)[1:], 2.0)


@pytest.mark.parametrize(
    ("fmt", "data", "reason"),
    [
        ("jpeg", np.zeros(0, np.uint8), BadInputReason.ZERO_SIZE),
        ("jpeg", np.arange(200, dtype=np.uint8), BadInputReason.TRUNCATED_DATA),
        ("16UC1; compressedDepth png", np.zeros(4, np.uint8), BadInputReason.TRUNCATED_DATA),
        ("16UC1; compressedDepth rvl", np.zeros(16, np.uint8), BadInputReason.UNKNOWN_ENCODING),
        ("mono16; compressedDepth png", np.zeros(16, np.uint8), BadInputReason.UNKNOWN_ENCODING),
    ],
)
def test_bad_compressed_images_are_refused_by_reason(fmt, data, reason) -> None:
    msg = T.CompressedImage(header=HEADER, format=fmt, data=data)
    decode = compressed_depth_to_depth if "Depth" in fmt else compressed_to_rgb
    with pytest.raises(ImageAdapterError) as err:
        decode(msg)
    assert err.value.reason is reason, err.value
