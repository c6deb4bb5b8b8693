"""``sensor_msgs/CompressedImage`` <-> numpy (JPEG / PNG colour, image_transport ``compressedDepth``).

Colour: ``format`` is ``jpeg`` / ``png`` or image_transport's ``"<encoding>; <jpeg|png> compressed <enc>"``;
the bytes are decoded with OpenCV into uint8 RGB (H, W, 3).

Depth (``compressedDepth``, PNG only): ``format`` is ``"16UC1; compressedDepth[ png]"`` or ``"32FC1; ..."``;
``data`` is a 12-byte header (int32 format, float32 ``depthQuantA``, float32 ``depthQuantB``, little endian)
then a 16-bit PNG. 16UC1 holds millimetres (0 invalid); 32FC1 holds quantised inverse depth
``q = depthQuantA / depth + depthQuantB`` (0 invalid), so ``depth = depthQuantA / (q - depthQuantB)`` m.
"""

from __future__ import annotations

import struct
from typing import Any

import cv2
import numpy as np

from maskmvs_ros.msgs.errors import BadInputReason, ImageAdapterError
from maskmvs_ros.msgs.flavours import MessageTypes, copy_header
from maskmvs_ros.msgs.image import _data_as_u8

__all__ = [
    "is_compressed",
    "compressed_to_rgb",
    "compressed_depth_to_depth",
    "compressed_from_rgb",
    "compressed_depth_from_depth",
]

_DEPTH_HEADER = struct.Struct("<iff")  # image_transport's compressed_depth ConfigHeader (12 bytes)


def is_compressed(msg: Any) -> bool:
    """True for a CompressedImage (it has ``format`` and no ``encoding``)."""
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def _decode(buf_u8: np.ndarray, flags: int, fmt: str) -> np.ndarray:
    if buf_u8.size == 0:
        raise ImageAdapterError(f"CompressedImage (format {fmt!r}) has no data", BadInputReason.ZERO_SIZE)
    image = cv2.imdecode(buf_u8, flags)
    if image is None or image.size == 0:
        raise ImageAdapterError(
            f"CompressedImage data ({buf_u8.size} bytes, format {fmt!r}) is not a decodable JPEG or PNG",
            BadInputReason.TRUNCATED_DATA,
        )
    return image


def compressed_to_rgb(msg: Any) -> np.ndarray:
    """Colour CompressedImage (JPEG or PNG) as uint8 RGB (H, W, 3); grey images are replicated."""
    fmt = str(msg.format)
    if "compresseddepth" in fmt.lower():
        raise ImageAdapterError(
            f"CompressedImage.format={fmt!r} is depth, not a colour image", BadInputReason.UNKNOWN_ENCODING
        )
    bgr = _decode(_data_as_u8(msg.data), cv2.IMREAD_COLOR, fmt)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def compressed_depth_to_depth(msg: Any) -> np.ndarray:
    """A ``compressedDepth`` CompressedImage as float32 metres (H, W), NaN invalid."""
    fmt = str(msg.format)
    encoding = fmt.split(";")[0].strip()
    if "compresseddepth" not in fmt.lower() or encoding not in ("16UC1", "32FC1") or "rvl" in fmt.lower():
        raise ImageAdapterError(
            f"CompressedImage.format={fmt!r}; expected '16UC1; compressedDepth png' or "
            "'32FC1; compressedDepth png' (RVL is not supported)",
            BadInputReason.UNKNOWN_ENCODING,
        )
    buf_u8 = _data_as_u8(msg.data)
    if buf_u8.size <= _DEPTH_HEADER.size:
        raise ImageAdapterError(
            f"compressedDepth data is {buf_u8.size} bytes; expected a 12-byte header and a PNG",
            BadInputReason.TRUNCATED_DATA,
        )
    _, quant_a, quant_b = _DEPTH_HEADER.unpack(buf_u8[: _DEPTH_HEADER.size].tobytes())
    raw_hw = _decode(buf_u8[_DEPTH_HEADER.size :], cv2.IMREAD_UNCHANGED, fmt)
    if raw_hw.ndim != 2 or raw_hw.dtype != np.uint16:
        raise ImageAdapterError(
            f"compressedDepth PNG is {raw_hw.dtype} with shape {raw_hw.shape}; expected one 16-bit channel",
            BadInputReason.BAD_ARRAY,
        )
    valid = raw_hw != 0
    if encoding == "16UC1":
        depth_hw = raw_hw.astype(np.float32) * np.float32(0.001)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            depth_hw = (np.float32(quant_a) / (raw_hw.astype(np.float32) - np.float32(quant_b))).astype(np.float32)
        valid &= np.isfinite(depth_hw) & (depth_hw > 0)
    depth_hw[~valid] = np.nan
    return depth_hw


def compressed_from_rgb(
    rgb_hw3: np.ndarray, header: Any, types: MessageTypes, fmt: str = "jpeg", quality: int = 90
) -> Any:
    """Encode uint8 RGB (H, W, 3) as a JPEG (``quality`` 0-100) or PNG CompressedImage of ``types``."""
    ext = {"jpeg": ".jpg", "png": ".png"}.get(fmt)
    if ext is None:
        raise ImageAdapterError(f"format={fmt!r}; expected 'jpeg' or 'png'", BadInputReason.UNKNOWN_ENCODING)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if fmt == "jpeg" else []
    ok, buf = cv2.imencode(ext, cv2.cvtColor(np.ascontiguousarray(rgb_hw3), cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ImageAdapterError(f"OpenCV could not encode shape={rgb_hw3.shape} as {fmt}", BadInputReason.BAD_ARRAY)
    return types.CompressedImage(
        header=copy_header(header, types), format=f"rgb8; {fmt} compressed bgr8", data=types.uint8_data(buf)
    )


def compressed_depth_from_depth(depth_hw: np.ndarray, header: Any, types: MessageTypes) -> Any:
    """Depth in metres (H, W), NaN invalid, as a ``16UC1; compressedDepth png`` CompressedImage (mm, 0 invalid)."""
    mm_hw = np.rint(np.asarray(depth_hw, dtype=np.float64) * 1000.0)
    valid = np.isfinite(mm_hw) & (mm_hw > 0) & (mm_hw <= np.iinfo(np.uint16).max)
    ok, png = cv2.imencode(".png", np.where(valid, mm_hw, 0).astype(np.uint16))
    if not ok:
        raise ImageAdapterError(
            f"OpenCV could not encode depth shape={depth_hw.shape} as PNG", BadInputReason.BAD_ARRAY
        )
    data = np.concatenate([np.frombuffer(_DEPTH_HEADER.pack(0, 0.0, 0.0), np.uint8), png.reshape(-1)])
    return types.CompressedImage(
        header=copy_header(header, types), format="16UC1; compressedDepth png", data=types.uint8_data(data)
    )
