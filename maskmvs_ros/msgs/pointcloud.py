"""Depth image -> ``sensor_msgs/PointCloud2`` (XYZ, float32) in the camera optical frame.

The cloud is *organised*: ``height x width`` points in pixel order, so point
``(v, u)`` belongs to depth pixel ``(v, u)``; invalid depth gives a NaN point
and ``is_dense = False`` (the usual layout of depth_image_proc's
``point_cloud_xyz``). Coordinates are metres in the optical frame of the
depth image (x right, y down, z forward)::

    x = (u - cx) * z / fx,   y = (v - cy) * z / fy

Works for both message flavours (:class:`~maskmvs_ros.msgs.flavours.MessageTypes`).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from maskmvs_ros.msgs.errors import BadInputReason, ImageAdapterError
from maskmvs_ros.msgs.flavours import MessageTypes, copy_header
from maskmvs_ros.msgs.image import MAX_IMAGE_PIXELS, _data_as_u8, check_pixel_count

__all__ = ["XYZ_FIELDS", "depth_to_points", "depth_to_pointcloud", "pointcloud_to_xyz"]

_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
XYZ_FIELDS: tuple[tuple[str, int], ...] = (("x", 0), ("y", 4), ("z", 8))
"""Field names and byte offsets of the XYZ layout (each FLOAT32, count 1, 12-byte points)."""


def depth_to_points(depth_hw: np.ndarray, K_33: np.ndarray) -> np.ndarray:
    """Back-project depth (m, NaN invalid) through pinhole ``K_33`` (px): (H, W, 3) float32 metres.

    Non-finite or non-positive depth gives NaN points.
    """
    depth = np.asarray(depth_hw, dtype=np.float32)
    K = np.asarray(K_33, dtype=np.float64)
    if depth.ndim != 2:
        raise ImageAdapterError(f"depth_hw shape={depth.shape}; expected (H, W)", BadInputReason.BAD_ARRAY)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ImageAdapterError(f"K_33={K.tolist()} must be a finite (3, 3) pinhole matrix", BadInputReason.BAD_ARRAY)
    h, w = depth.shape
    with np.errstate(invalid="ignore"):
        z = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(np.nan))
    u = ((np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0]))[None, :]
    v = ((np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1]))[:, None]
    xyz = np.empty((h, w, 3), dtype=np.float32)
    xyz[..., 0] = u * z
    xyz[..., 1] = v * z
    xyz[..., 2] = z
    return xyz


def depth_to_pointcloud(depth_hw: np.ndarray, K_33: np.ndarray, header: Any, types: MessageTypes) -> Any:
    """An organised XYZ PointCloud2 of ``types`` from depth (m) and its intrinsics (px).

    ``header`` is copied: the cloud is in the depth image's optical frame.
    """
    xyz = depth_to_points(depth_hw, K_33)
    h, w = xyz.shape[:2]
    fields = [types.PointField(name=name, offset=offset, datatype=_FLOAT32, count=1) for name, offset in XYZ_FIELDS]
    return types.PointCloud2(
        header=copy_header(header, types),
        height=int(h),
        width=int(w),
        fields=fields,
        is_bigendian=sys.byteorder == "big",
        point_step=12,
        row_step=12 * int(w),
        data=types.uint8_data(xyz),
        is_dense=False,
    )


def pointcloud_to_xyz(msg: Any, max_points: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """(H, W, 3) float32 metres of an XYZ PointCloud2 (float32 x, y, z fields, any point_step).

    ``height * width`` above ``max_points``, a ``point_step`` too small for the
    fields, or ``data`` shorter than the layout says is refused before the
    output is allocated.
    """
    offsets = {f.name: int(f.offset) for f in msg.fields if int(f.datatype) == _FLOAT32}
    missing = [name for name, _ in XYZ_FIELDS if name not in offsets]
    if missing:
        raise ImageAdapterError(
            f"PointCloud2.fields lack float32 {missing} (have {[f.name for f in msg.fields]})", BadInputReason.BAD_ARRAY
        )
    h, w, step = int(msg.height), int(msg.width), int(msg.point_step)
    if h <= 0 or w <= 0:
        raise ImageAdapterError(f"PointCloud2 size height={h} width={w} is empty", BadInputReason.ZERO_SIZE)
    check_pixel_count(h, w, max_points, "PointCloud2")
    if step < max(offsets[name] for name, _ in XYZ_FIELDS) + 4:
        raise ImageAdapterError(
            f"PointCloud2.point_step={step} is smaller than its xyz fields (offsets {offsets})", BadInputReason.BAD_STEP
        )
    buf_u8 = _data_as_u8(msg.data)
    if buf_u8.size < int(msg.row_step) * h or int(msg.row_step) < step * w:
        raise ImageAdapterError(
            f"len(PointCloud2.data)={buf_u8.size} is less than row_step*height={msg.row_step}*{h}",
            BadInputReason.TRUNCATED_DATA,
        )
    dtype = np.dtype(">f4" if msg.is_bigendian else "<f4")
    out = np.empty((h, w, 3), dtype=np.float32)
    for i, (name, _) in enumerate(XYZ_FIELDS):
        out[..., i] = np.ndarray(
            (h, w), dtype=dtype, buffer=buf_u8, offset=offsets[name], strides=(int(msg.row_step), step)
        )
    return out
