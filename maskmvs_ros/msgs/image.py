"""``sensor_msgs/Image`` <-> numpy, for rclpy messages and rosbags dataclasses alike.

Readers duck-type the message (``height``, ``width``, ``encoding``, ``step``,
``is_bigendian``, ``data``) and return numpy *views* of ``data`` whenever the
layout allows it: ``step`` padding becomes a row stride, ``bgr8`` a reversed
channel stride, ``rgba8`` a channel slice. A view shares memory with the
message (and is read-only when the message's buffer is). Copies happen only
for byte-swapping, unit conversion (16UC1 millimetres to metres) and
replacing non-finite 32FC1 values by NaN.

Units: depth out of :func:`image_to_depth` is float32 metres with NaN where
invalid (REP 118): 16UC1 is millimetres with 0 invalid, 32FC1 is metres with
every non-finite value invalid.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from maskmvs_ros.msgs.errors import BadInputReason, ImageAdapterError
from maskmvs_ros.msgs.flavours import MessageTypes, copy_header

__all__ = [
    "MAX_IMAGE_PIXELS",
    "check_pixel_count",
    "ENCODINGS",
    "COLOUR_ENCODINGS",
    "DEPTH_ENCODINGS",
    "image_view",
    "image_to_numpy",
    "image_to_rgb",
    "image_to_depth",
    "make_image",
    "image_from_numpy",
    "depth_to_image",
]


@dataclass(frozen=True)
class _Encoding:
    dtype: np.dtype
    channels: int

    @property
    def bytes_per_pixel(self) -> int:
        return self.dtype.itemsize * self.channels


_U8, _U16, _F32 = np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32)

ENCODINGS: dict[str, _Encoding] = {
    "rgb8": _Encoding(_U8, 3),
    "bgr8": _Encoding(_U8, 3),
    "rgba8": _Encoding(_U8, 4),
    "bgra8": _Encoding(_U8, 4),
    "8UC3": _Encoding(_U8, 3),
    "mono8": _Encoding(_U8, 1),
    "8UC1": _Encoding(_U8, 1),
    "mono16": _Encoding(_U16, 1),
    "16UC1": _Encoding(_U16, 1),
    "32FC1": _Encoding(_F32, 1),
}
"""Supported encodings: element dtype and channel count."""

# Channel index expressions that turn each colour layout into RGB, as views.
_TO_RGB: dict[str, Any] = {
    "rgb8": slice(None),
    "8UC3": slice(None),  # no colour order of its own: taken as stored (RGB)
    "bgr8": slice(None, None, -1),
    "rgba8": slice(0, 3),
    "bgra8": slice(2, None, -1),
}
COLOUR_ENCODINGS = frozenset(_TO_RGB)
DEPTH_ENCODINGS = frozenset({"16UC1", "mono16", "32FC1"})

_HOST_BIG_ENDIAN = sys.byteorder == "big"

MAX_IMAGE_PIXELS = 4096 * 4096
"""Default largest ``height * width`` accepted (16.8 Mpx: 4K UHD and DCI 4K fit)."""


def check_pixel_count(height: int, width: int, max_pixels: int, what: str) -> None:
    """Raise ``ImageAdapterError(TOO_LARGE)`` when ``height * width`` exceeds ``max_pixels``."""
    if height * width > max_pixels:
        raise ImageAdapterError(
            f"{what} height={height} width={width} is {height * width} pixels, more than max_image_pixels={max_pixels}",
            BadInputReason.TOO_LARGE,
        )


def _encoding_of(encoding: str) -> _Encoding:
    try:
        return ENCODINGS[encoding]
    except KeyError:
        raise ImageAdapterError(
            f"Image.encoding={encoding!r} is not supported; expected one of {sorted(ENCODINGS)}",
            BadInputReason.UNKNOWN_ENCODING,
        ) from None


def _data_as_u8(data: Any) -> np.ndarray:
    """Flat uint8 view of a message ``data`` field (array.array, numpy, bytes)."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8)
    try:
        return np.frombuffer(data, dtype=np.uint8)
    except TypeError:  # a plain list of ints: one copy, unavoidable
        return np.asarray(data, dtype=np.uint8)


def image_view(msg: Any, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """The pixels of ``msg`` in their stored layout, as a view of ``msg.data``.

    Sizes are checked (against ``max_pixels`` and the length of ``data``)
    before anything is allocated.

    Returns:
        (H, W) for one channel, else (H, W, C), with the encoding's element
        type in the message's byte order (``>u2`` for big-endian 16-bit).

    Raises:
        ImageAdapterError: unknown encoding, zero size, more than
            ``max_pixels``, ``step`` smaller than a row, or ``data`` shorter
            than ``step * height``.
    """
    enc = _encoding_of(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise ImageAdapterError(
            f"Image size height={height} width={width} is empty (encoding {msg.encoding!r})",
            BadInputReason.ZERO_SIZE,
        )
    check_pixel_count(height, width, max_pixels, "Image")
    row_bytes = width * enc.bytes_per_pixel
    if step < row_bytes:
        raise ImageAdapterError(
            f"Image.step={step} is less than width*bytes_per_pixel={width}*{enc.bytes_per_pixel}"
            f"={row_bytes} for encoding {msg.encoding!r}",
            BadInputReason.BAD_STEP,
        )
    buf_u8 = _data_as_u8(msg.data)
    if buf_u8.size < step * height:
        raise ImageAdapterError(
            f"len(Image.data)={buf_u8.size} is less than step*height={step}*{height}={step * height}",
            BadInputReason.TRUNCATED_DATA,
        )
    dtype = enc.dtype
    if dtype.itemsize > 1 and bool(msg.is_bigendian) != _HOST_BIG_ENDIAN:
        dtype = dtype.newbyteorder()
    item = dtype.itemsize
    shape: tuple[int, ...]
    strides: tuple[int, ...]
    if enc.channels == 1:
        shape, strides = (height, width), (step, item)
    else:
        shape, strides = (height, width, enc.channels), (step, item * enc.channels, item)
    return np.ndarray(shape=shape, dtype=dtype, buffer=buf_u8, offset=0, strides=strides)


def _native(view: np.ndarray) -> np.ndarray:
    """``view`` in host byte order (a copy only when it has to be swapped)."""
    return view if view.dtype.isnative else view.astype(view.dtype.newbyteorder("="))


def image_to_rgb(msg: Any, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Colour image as uint8 RGB (H, W, 3).

    rgb8, bgr8, rgba8, bgra8 and 8UC3 come back as views (possibly with a
    negative channel stride; use ``np.ascontiguousarray`` before torch).
    mono8/8UC1 are replicated to three channels (a copy).
    """
    view = image_view(msg, max_pixels)
    encoding = msg.encoding
    if encoding in _TO_RGB:
        return view[..., _TO_RGB[encoding]]
    if encoding in ("mono8", "8UC1"):
        return np.repeat(view[..., None], 3, axis=2)
    raise ImageAdapterError(
        f"Image.encoding={encoding!r} is not a colour encoding; expected one of "
        f"{sorted(COLOUR_ENCODINGS | {'mono8', '8UC1'})}",
        BadInputReason.UNKNOWN_ENCODING,
    )


def image_to_depth(msg: Any, metres_per_unit: float = 0.001, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Depth image as float32 metres (H, W), NaN where invalid.

    Args:
        msg: Image with encoding 16UC1/mono16 (integer units, 0 invalid) or
            32FC1 (metres, non-finite invalid).
        metres_per_unit: scale of 16-bit depth; REP 118 says millimetres.
        max_pixels: largest ``height * width`` accepted.

    A little-endian, finite-or-NaN 32FC1 image is returned as a view.
    """
    view = image_view(msg, max_pixels)
    encoding = msg.encoding
    if encoding == "32FC1":
        depth_hw = _native(view)
        if np.isinf(depth_hw).any():
            depth_hw = np.where(np.isfinite(depth_hw), depth_hw, np.float32(np.nan))
        return depth_hw
    if encoding in ("16UC1", "mono16"):
        raw_hw = view
        depth_hw = raw_hw.astype(np.float32) * np.float32(metres_per_unit)
        depth_hw[raw_hw == 0] = np.nan
        return depth_hw
    raise ImageAdapterError(
        f"Image.encoding={encoding!r} is not a depth encoding; expected one of {sorted(DEPTH_ENCODINGS)}",
        BadInputReason.UNKNOWN_ENCODING,
    )


def image_to_numpy(msg: Any) -> np.ndarray:
    """Any supported image in its natural numpy form.

    Colour encodings: uint8 RGB (H, W, 3). mono8/8UC1: uint8 (H, W).
    mono16: uint16 (H, W). 16UC1 and 32FC1: float32 metres (H, W), NaN invalid.
    """
    encoding = msg.encoding
    if encoding in COLOUR_ENCODINGS:
        return image_to_rgb(msg)
    if encoding in ("16UC1", "32FC1"):
        return image_to_depth(msg)
    return _native(image_view(msg))


def make_image(
    types: MessageTypes,
    header: Any,
    height: int,
    width: int,
    encoding: str,
    step: int,
    data: Any,
    is_bigendian: bool = _HOST_BIG_ENDIAN,
) -> Any:
    """Low-level Image builder: the fields as given, ``data`` packed for the flavour.

    ``header`` is copied (stamp and frame_id) into a header of ``types``.
    Use it to build padded or big-endian images; :func:`image_from_numpy`
    covers the common case.
    """
    return types.Image(
        header=copy_header(header, types),
        height=int(height),
        width=int(width),
        encoding=str(encoding),
        is_bigendian=int(bool(is_bigendian)),
        step=int(step),
        data=types.uint8_data(data),
    )


def image_from_numpy(array: np.ndarray, encoding: str, header: Any, types: MessageTypes) -> Any:
    """Pack a numpy image into an Image of ``types`` (no row padding, host byte order).

    Args:
        array: (H, W, C) for multi-channel encodings, (H, W) for one channel,
            with the encoding's dtype: uint8 for rgb8/bgr8/rgba8/bgra8/8UC3/
            mono8/8UC1, uint16 for mono16/16UC1, float32 (metres) for 32FC1.
            The channel order is taken as the encoding's (no reordering).
        encoding: a key of :data:`ENCODINGS`.
        header: copied into the new message.
        types: message flavour to build.
    """
    enc = _encoding_of(encoding)
    array = np.asarray(array)
    expected = "(H, W)" if enc.channels == 1 else f"(H, W, {enc.channels})"
    shape_ok = array.ndim == 2 if enc.channels == 1 else (array.ndim == 3 and array.shape[2] == enc.channels)
    if not shape_ok or array.dtype != enc.dtype:
        raise ImageAdapterError(
            f"array shape={array.shape} dtype={array.dtype} does not fit encoding {encoding!r}; "
            f"expected shape {expected} dtype {enc.dtype}",
            BadInputReason.BAD_ARRAY,
        )
    height, width = array.shape[:2]
    if height == 0 or width == 0:
        raise ImageAdapterError(
            f"array shape={array.shape} is empty for encoding {encoding!r}", BadInputReason.ZERO_SIZE
        )
    return make_image(types, header, height, width, encoding, width * enc.bytes_per_pixel, array)


def depth_to_image(depth_hw: np.ndarray, header: Any, types: MessageTypes, encoding: str = "32FC1") -> Any:
    """Depth in metres (H, W), NaN invalid, as a 32FC1 (default) or 16UC1 Image.

    32FC1: float32 metres, ``step = width * 4``, no padding. 16UC1: rounded
    millimetres, with NaN, non-finite, non-positive and > 65.535 m written as 0.
    ``header`` is copied.
    """
    depth_hw = np.asarray(depth_hw)
    if depth_hw.ndim != 2 or not np.issubdtype(depth_hw.dtype, np.floating):
        raise ImageAdapterError(
            f"depth_hw shape={depth_hw.shape} dtype={depth_hw.dtype}; expected (H, W) float metres",
            BadInputReason.BAD_ARRAY,
        )
    if encoding == "32FC1":
        return image_from_numpy(depth_hw.astype(np.float32, copy=False), "32FC1", header, types)
    if encoding == "16UC1":
        mm_hw = np.rint(depth_hw.astype(np.float64) * 1000.0)
        valid = np.isfinite(mm_hw) & (mm_hw > 0) & (mm_hw <= np.iinfo(np.uint16).max)
        return image_from_numpy(np.where(valid, mm_hw, 0).astype(np.uint16), "16UC1", header, types)
    raise ImageAdapterError(
        f"encoding={encoding!r} is not a depth output encoding; expected '32FC1' or '16UC1'",
        BadInputReason.UNKNOWN_ENCODING,
    )
