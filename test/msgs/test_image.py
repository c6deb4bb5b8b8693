"""sensor_msgs/Image <-> numpy on rclpy messages and rosbags dataclasses."""

import os
import subprocess
import sys
import timeit
from pathlib import Path

import numpy as np
import pytest

from maskmvs_ros.errors import MaskMVSError
from maskmvs_ros.msgs.errors import AdapterError, BadInputReason, ImageAdapterError
from maskmvs_ros.msgs.flavours import Flavour, make_header, rclpy_types, rosbags_types, stamp_ns
from maskmvs_ros.msgs.image import (
    ENCODINGS,
    depth_to_image,
    image_from_numpy,
    image_to_depth,
    image_to_numpy,
    image_to_rgb,
    image_view,
    make_image,
)

H, W = 5, 7
RNG = np.random.default_rng(0)


def _array_for(encoding: str) -> np.ndarray:
    enc = ENCODINGS[encoding]
    shape = (H, W) if enc.channels == 1 else (H, W, enc.channels)
    if enc.dtype == np.float32:
        depth = RNG.uniform(0.2, 9.0, shape).astype(np.float32)
        depth[0, 0] = np.nan
        return depth
    if enc.dtype == np.uint16:
        raw = RNG.integers(1, 65535, shape, dtype=np.uint16)
        raw[1, 2] = 0
        return raw
    return RNG.integers(0, 256, shape, dtype=np.uint8)


def _expected(encoding: str, array: np.ndarray) -> np.ndarray:
    """What image_to_numpy must return for a message holding ``array``."""
    if encoding == "bgr8":
        return array[..., ::-1]
    if encoding == "rgba8":
        return array[..., :3]
    if encoding == "bgra8":
        return array[..., 2::-1]
    if encoding == "16UC1":
        depth = array.astype(np.float32) * np.float32(0.001)
        depth[array == 0] = np.nan
        return depth
    return array


def _padded_message(types, array: np.ndarray, encoding: str, pad: int, big_endian: bool = False):
    """An Image whose rows carry ``pad`` bytes of garbage, built by hand."""
    enc = ENCODINGS[encoding]
    row_bytes = W * enc.bytes_per_pixel
    dtype = enc.dtype.newbyteorder(">") if big_endian else enc.dtype.newbyteorder("<")
    rows = array.astype(dtype).reshape(H, -1).view(np.uint8).reshape(H, row_bytes)
    padded = np.full((H, row_bytes + pad), 0xAB, dtype=np.uint8)
    padded[:, :row_bytes] = rows
    header = make_header(42, "cam", types)
    return make_image(types, header, H, W, encoding, row_bytes + pad, padded.tobytes(), is_bigendian=big_endian)


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_every_encoding_round_trips(types, encoding):
    array = _array_for(encoding)
    msg = image_from_numpy(array, encoding, make_header(7, "cam", types), types)
    assert msg.step == W * ENCODINGS[encoding].bytes_per_pixel
    assert (msg.height, msg.width, msg.encoding) == (H, W, encoding)
    np.testing.assert_array_equal(image_to_numpy(msg), _expected(encoding, array))
    np.testing.assert_array_equal(image_view(msg), array)


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
@pytest.mark.parametrize("pad", [1, 3, 64])
def test_padded_step_is_honoured(types, encoding, pad):
    array = _array_for(encoding)
    msg = _padded_message(types, array, encoding, pad)
    out = image_to_numpy(msg)
    np.testing.assert_array_equal(out, _expected(encoding, array))


@pytest.mark.parametrize("encoding", ["16UC1", "mono16", "32FC1"])
def test_big_endian_multibyte_images(types, encoding):
    array = _array_for(encoding)
    msg = _padded_message(types, array, encoding, pad=2, big_endian=True)
    out = image_to_numpy(msg)
    assert out.dtype.isnative
    np.testing.assert_array_equal(out, _expected(encoding, array))


def test_big_endian_16uc1_bytes_are_read_most_significant_first(types):
    # 1000 mm = 0x03E8, stored big-endian as bytes 03 E8
    msg = make_image(types, make_header(0, "c", types), 1, 1, "16UC1", 2, bytes([0x03, 0xE8]), is_bigendian=True)
    assert image_to_depth(msg)[0, 0] == pytest.approx(1.0)


def test_readers_return_views_not_copies(types):
    for encoding in ("rgb8", "bgr8", "rgba8", "bgra8", "8UC3"):
        msg = image_from_numpy(_array_for(encoding), encoding, make_header(0, "c", types), types)
        assert np.shares_memory(image_to_rgb(msg), image_view(msg)), encoding
    depth = _array_for("32FC1")
    padded = _padded_message(types, depth, "32FC1", pad=4)
    assert np.shares_memory(image_to_depth(padded), image_view(padded))


def test_32fc1_non_finite_becomes_nan(types):
    depth = np.array([[1.0, np.inf, -np.inf, np.nan]], dtype=np.float32)
    out = image_to_depth(image_from_numpy(depth, "32FC1", make_header(0, "c", types), types))
    assert out.dtype == np.float32
    assert out[0, 0] == 1.0 and np.all(np.isnan(out[0, 1:]))


def test_depth_to_image_is_32fc1_without_padding_and_copies_header(types):
    depth = _array_for("32FC1")
    source_header = make_header(1_700_000_000_123_456_789, "camera_optical", rclpy_types())
    msg = depth_to_image(depth, source_header, types)
    assert msg.encoding == "32FC1" and msg.step == W * 4 and len(msg.data) == W * 4 * H
    assert msg.header is not source_header
    assert stamp_ns(msg.header) == 1_700_000_000_123_456_789
    assert msg.header.frame_id == "camera_optical"
    np.testing.assert_array_equal(image_to_depth(msg), depth)


def test_depth_to_16uc1_round_trips_millimetres(types):
    depth = np.array([[1.2344, np.nan, 0.0, 70.0]], dtype=np.float32)
    msg = depth_to_image(depth, make_header(0, "c", types), types, encoding="16UC1")
    back = image_to_depth(msg)
    assert back[0, 0] == pytest.approx(1.234, abs=1e-6)
    assert np.all(np.isnan(back[0, 1:]))


def test_mono8_to_rgb_replicates_channels(types):
    gray = _array_for("mono8")
    rgb = image_to_rgb(image_from_numpy(gray, "mono8", make_header(0, "c", types), types))
    assert rgb.shape == (H, W, 3)
    np.testing.assert_array_equal(rgb[..., 1], gray)


def _raises(call, reason: BadInputReason, *fragments: str) -> AdapterError:
    with pytest.raises(ImageAdapterError) as info:
        call()
    err = info.value
    assert isinstance(err, MaskMVSError)
    assert err.reason is reason
    for fragment in fragments:
        assert fragment in str(err), (fragment, str(err))
    return err


def test_unknown_encoding(types):
    msg = make_image(types, make_header(0, "c", types), H, W, "yuv422", W * 2, bytes(H * W * 2))
    _raises(lambda: image_to_numpy(msg), BadInputReason.UNKNOWN_ENCODING, "encoding", "yuv422")


def test_truncated_data(types):
    msg = make_image(types, make_header(0, "c", types), H, W, "rgb8", W * 3, bytes(H * W * 3 - 1))
    _raises(lambda: image_to_rgb(msg), BadInputReason.TRUNCATED_DATA, "len(Image.data)=104", "step*height")


def test_step_smaller_than_row(types):
    msg = make_image(types, make_header(0, "c", types), H, W, "32FC1", W * 4 - 1, bytes(H * W * 4))
    _raises(lambda: image_to_depth(msg), BadInputReason.BAD_STEP, "Image.step=27", "width*bytes_per_pixel")


@pytest.mark.parametrize(("height", "width"), [(0, W), (H, 0)])
def test_zero_size(types, height, width):
    msg = make_image(types, make_header(0, "c", types), height, width, "mono8", width, bytes(H * W))
    _raises(lambda: image_to_numpy(msg), BadInputReason.ZERO_SIZE, f"height={height}", f"width={width}")


def test_wrong_kind_of_encoding_for_reader(types):
    depth = image_from_numpy(_array_for("32FC1"), "32FC1", make_header(0, "c", types), types)
    _raises(lambda: image_to_rgb(depth), BadInputReason.UNKNOWN_ENCODING, "'32FC1'", "not a colour encoding")
    rgb = image_from_numpy(_array_for("rgb8"), "rgb8", make_header(0, "c", types), types)
    _raises(lambda: image_to_depth(rgb), BadInputReason.UNKNOWN_ENCODING, "'rgb8'", "not a depth encoding")


def test_builder_rejects_array_that_does_not_fit_encoding(types):
    header = make_header(0, "c", types)
    _raises(
        lambda: image_from_numpy(np.zeros((H, W), np.float64), "32FC1", header, types),
        BadInputReason.BAD_ARRAY,
        "dtype=float64",
        "'32FC1'",
    )
    _raises(
        lambda: image_from_numpy(np.zeros((H, W), np.uint8), "rgb8", header, types),
        BadInputReason.BAD_ARRAY,
        "shape=(5, 7)",
    )


def test_rosbags_cdr_round_trip_of_image():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = rosbags_types(store)
    depth = _array_for("32FC1")
    msg = depth_to_image(depth, make_header(123, "cam", types), types)
    back = store.deserialize_cdr(store.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)
    np.testing.assert_array_equal(image_to_depth(back), depth)
    assert stamp_ns(back.header) == 123


def test_rclpy_serialised_image_reads_back_in_both_flavours(monkeypatch):
    """Rclpy CDR bytes decode in rclpy and in rosbags; both read the same pixels (no DDS)."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", "57")
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore

    types = rclpy_types()
    bgr = _array_for("bgr8")
    raw = serialize_message(image_from_numpy(bgr, "bgr8", make_header(9, "cam", types), types))
    via_rclpy = deserialize_message(raw, types.Image)
    store = get_typestore(Stores.ROS2_JAZZY)
    via_rosbags = store.deserialize_cdr(raw, "sensor_msgs/msg/Image")
    np.testing.assert_array_equal(image_to_rgb(via_rclpy), bgr[..., ::-1])
    np.testing.assert_array_equal(image_to_rgb(via_rosbags), bgr[..., ::-1])


def test_vga_conversion_is_fast(types):
    header = make_header(0, "c", types)
    rgb_hw3 = RNG.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    depth_hw = RNG.uniform(0.5, 5.0, (480, 640)).astype(np.float32)
    rgb_msg = image_from_numpy(rgb_hw3, "rgb8", header, types)
    read_s = min(timeit.repeat(lambda: image_to_rgb(rgb_msg), number=20, repeat=5)) / 20
    build_s = min(timeit.repeat(lambda: depth_to_image(depth_hw, header, types), number=20, repeat=5)) / 20
    assert read_s < 2e-3 and build_s < 2e-3, (types.flavour, read_s, build_s)
    if types.flavour is Flavour.RCLPY:
        assert type(depth_to_image(depth_hw, header, types).data).__name__ == "array"


def test_importing_adapters_does_not_import_rclpy():
    code = (
        "import sys, msg_adapters, maskmvs_ros.msgs, maskmvs_ros.stream.pose_buffer, maskmvs_ros.stream.keyframes; "
        "sys.exit(int('rclpy' in sys.modules))"
    )
    repo_root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [repo_root, os.environ.get("PYTHONPATH")])))
    assert subprocess.run([sys.executable, "-c", code], env=env, timeout=60).returncode == 0


def test_adapter_errors_survive_pickling(types):
    import pickle

    msg = make_image(types, make_header(0, "c", types), H, W, "rgb8", W * 3 - 1, bytes(H * W * 3))
    with pytest.raises(ImageAdapterError) as info:
        image_to_rgb(msg)
    back = pickle.loads(pickle.dumps(info.value))
    assert type(back) is ImageAdapterError and back.reason is BadInputReason.BAD_STEP and str(back) == str(info.value)
