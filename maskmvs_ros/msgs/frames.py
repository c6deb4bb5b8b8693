"""Per-frame message decoding shared by the live node and replay (no rclpy import).

:class:`FrameDecoder` turns the messages of one camera into what
:class:`maskmvs_ros.stream.pipeline.DepthPipeline` takes:

* ``set_camera_info(msg)``: the latest ``sensor_msgs/CameraInfo``; its
  intrinsics and undistortion maps are built once per distinct calibration
  and cached.
* ``decode_image(msg) -> (rgb_hw3, K_33)``: an Image or a CompressedImage
  (JPEG / PNG) as uint8 RGB, rectified (lens
  distortion removed) and ``K_33`` in pixels of that image, after checking that
  the image has the CameraInfo's size (after binning and ROI).
* ``decode_pose(msg) -> world_T_cam``: the (4, 4) camera-to-world matrix in
  metres of a ``pose_stamped`` / ``pose_with_covariance`` / ``odometry`` (or
  ``TransformStamped``) message, with the static camera extrinsic and the
  body-to-optical rotation applied as the node parameters say. A message
  whose position is non-finite marks tracking loss: it decodes to an all-NaN
  matrix (:func:`is_tracking_loss`), which :meth:`DepthPipeline.add_pose`
  treats as such.

:class:`StampOrder` checks that the header stamps (int ns) of one stream go
forwards; a jump back by more than ``max_gap_s`` is a clock reset (a bag
loop, a restarted driver), not a bad message.

Messages of either flavour (rclpy or rosbags dataclasses) work alike. Bad
input raises an :class:`~maskmvs_ros.msgs.errors.AdapterError` subclass whose
``reason`` is a :class:`~maskmvs_ros.msgs.errors.BadInputReason`; an image that
arrives before any CameraInfo raises :class:`NoCameraInfoError` (a
:class:`CameraInfoAdapterError`), which callers map to
``DropReason.NO_CAMERA_INFO``.

Example::

    decoder = FrameDecoder.from_params(params)      # maskmvs_ros.stream.params.NodeParams
    decoder.set_camera_info(info_msg)
    rgb_hw3, K_33 = decoder.decode_image(image_msg)
    world_T_cam = decoder.decode_pose(pose_msg)
    images = StampOrder(max_gap_s=1.0, strict=True)
    images.check(stamp_ns(image_msg.header))         # StampCheck.IN_ORDER, BACKWARDS or CLOCK_RESET
"""

from __future__ import annotations

import enum
from collections import OrderedDict
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any, cast

import numpy as np

from maskmvs_ros.msgs.camera_info import (
    Intrinsics,
    Undistorter,
    camera_info_to_intrinsics,
    check_image_matches_info,
)
from maskmvs_ros.msgs.compressed import compressed_to_rgb, is_compressed
from maskmvs_ros.msgs.errors import BadInputReason, CameraInfoAdapterError, PoseAdapterError
from maskmvs_ros.msgs.image import MAX_IMAGE_PIXELS, image_to_rgb, image_view
from maskmvs_ros.msgs.pose import PoseType, matrix_from_xyz_quat, pose_to_matrix

__all__ = [
    "FrameDecoder",
    "NoCameraInfoError",
    "POSE_MSGTYPES",
    "IDENTITY_EXTRINSIC",
    "StampCheck",
    "StampOrder",
    "is_tracking_loss",
]

IDENTITY_EXTRINSIC: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
"""``x y z qx qy qz qw`` of "the camera is the pose's child frame"."""

POSE_MSGTYPES: dict[PoseType, str] = {
    PoseType.POSE_STAMPED: "geometry_msgs/msg/PoseStamped",
    PoseType.POSE_WITH_COVARIANCE: "geometry_msgs/msg/PoseWithCovarianceStamped",
    PoseType.ODOMETRY: "nav_msgs/msg/Odometry",
    PoseType.TRANSFORM: "geometry_msgs/msg/TransformStamped",
}
"""ROS message type of each pose layout (for topic type checks)."""

_CACHE_SIZE = 4  # distinct calibrations whose undistortion maps are kept


class NoCameraInfoError(CameraInfoAdapterError):
    """An image arrived before any usable CameraInfo (``DropReason.NO_CAMERA_INFO``)."""

    def __init__(self, message: str, reason: BadInputReason = BadInputReason.BAD_INTRINSICS) -> None:
        super().__init__(message, reason)


def _calibration_key(msg: Any) -> tuple:
    """Everything of a CameraInfo that changes the intrinsics or the maps (not the header)."""
    roi = msg.roi
    return (
        int(msg.width),
        int(msg.height),
        str(msg.distortion_model),
        tuple(float(v) for v in msg.d),
        tuple(float(v) for v in msg.k),
        tuple(float(v) for v in msg.p),
        int(msg.binning_x),
        int(msg.binning_y),
        int(roi.x_offset),
        int(roi.y_offset),
        int(roi.width),
        int(roi.height),
    )


class FrameDecoder:
    """Image + CameraInfo -> rectified RGB and K; pose message -> ``world_T_cam``.

    Args:
        pose_type: layout of the pose messages (``PoseType`` or its value).
        camera_extrinsic: static camera optical frame in the pose's child
            frame, ``(x, y, z, qx, qy, qz, qw)`` (m) or a (4, 4) matrix.
        pose_is_body_frame: the frame above uses the ROS body convention
            (x forward, z up); the fixed body-to-optical rotation is appended.
        rectified: the images are already rectified (``image_rect``): K from
            ``P[:, :3]``, no undistortion.
        undistort_alpha: None keeps K for the undistorted image; else the
            ``alpha`` / ``balance`` of the new camera matrix (see
            :meth:`Intrinsics.undistorter`).
        max_image_pixels: larger images and CameraInfos are refused
            (``BadInputReason.TOO_LARGE``) before anything is allocated.
    """

    def __init__(
        self,
        pose_type: PoseType | str = PoseType.POSE_STAMPED,
        camera_extrinsic: Sequence[float] | np.ndarray | None = None,
        pose_is_body_frame: bool = False,
        rectified: bool = False,
        undistort_alpha: float | None = None,
        max_image_pixels: int = MAX_IMAGE_PIXELS,
    ) -> None:
        self.max_image_pixels = int(max_image_pixels)
        try:
            self.pose_type = PoseType(pose_type)
        except ValueError:
            raise PoseAdapterError(
                f"pose_type={pose_type!r} is not one of {[k.value for k in PoseType]}",
                BadInputReason.UNKNOWN_MESSAGE,
            ) from None
        self.body_to_optical = bool(pose_is_body_frame)
        self.rectified = bool(rectified)
        self.undistort_alpha = undistort_alpha
        self.child_T_cam = self._extrinsic(camera_extrinsic)
        self._cache: OrderedDict[tuple, tuple[Intrinsics, Undistorter]] = OrderedDict()
        self._current: Undistorter | None = None
        self._current_raw: Intrinsics | None = None
        self._current_key: tuple | None = None
        self.camera_info_errors = 0
        """Number of refused CameraInfo messages."""
        self.camera_info_changes = 0
        """Number of times the calibration in use changed (the first CameraInfo included)."""

    @classmethod
    def from_params(cls, params: Any, rectified: bool = False) -> FrameDecoder:
        """A decoder for node parameters.

        ``params`` is anything with ``pose_type``, ``camera_extrinsic`` and ``pose_is_body_frame`` attributes,
        e.g. NodeParams.
        """
        return cls(
            max_image_pixels=getattr(params, "max_image_pixels", MAX_IMAGE_PIXELS),
            pose_type=params.pose_type,
            camera_extrinsic=params.camera_extrinsic,
            pose_is_body_frame=params.pose_is_body_frame,
            rectified=rectified,
        )

    @staticmethod
    def _extrinsic(extrinsic: Sequence[float] | np.ndarray | None) -> np.ndarray | None:
        if extrinsic is None:
            return None
        values = np.asarray(extrinsic, dtype=np.float64)
        if values.shape == (7,):
            if np.array_equal(values, IDENTITY_EXTRINSIC):
                return None
            return matrix_from_xyz_quat(values[:3], values[3:], "camera_extrinsic xyz", "camera_extrinsic quaternion")
        if values.shape == (4, 4) and np.all(np.isfinite(values)):
            return None if np.array_equal(values, np.eye(4)) else values.copy()
        raise PoseAdapterError(
            f"camera_extrinsic={values.tolist()}; expected x y z qx qy qz qw or a finite (4, 4) matrix",
            BadInputReason.BAD_ARRAY,
        )

    # -- camera info and images -------------------------------------------------

    @property
    def has_camera_info(self) -> bool:
        """True once a usable CameraInfo was set."""
        return self._current is not None

    @property
    def intrinsics(self) -> Intrinsics | None:
        """The pinhole intrinsics (px) of the images :meth:`decode_image` returns."""
        return self._current.intrinsics if self._current is not None else None

    @property
    def raw_intrinsics(self) -> Intrinsics | None:
        """The CameraInfo's own intrinsics (px, with its lens distortion), before rectification."""
        return self._current_raw

    def set_camera_info(self, msg: Any) -> Intrinsics:
        """Use ``msg`` for the following images; returns the rectified intrinsics.

        Raises:
            CameraInfoAdapterError: the CameraInfo is unusable (the previous
                one, if any, stays in use).
        """
        key = _calibration_key(msg)
        if key == self._current_key:  # the usual case: the same calibration with every image
            return cast(Undistorter, self._current).intrinsics
        cached = self._cache.get(key)
        if cached is None:
            try:
                raw = camera_info_to_intrinsics(msg, rectified=self.rectified, max_pixels=self.max_image_pixels)
            except CameraInfoAdapterError:
                self.camera_info_errors += 1
                raise
            cached = (raw, raw.undistorter(self.undistort_alpha))
            self._cache[key] = cached
            while len(self._cache) > _CACHE_SIZE:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        self._current_raw, self._current = cached
        self._current_key = key
        self.camera_info_changes += 1
        return self._current.intrinsics

    def check_image(self, msg: Any) -> None:
        """The checks of :meth:`decode_image` that need neither a CameraInfo nor a copy.

        Raw Images: encoding, size, ``max_image_pixels``, step, data length; CompressedImages pass.

        Raises:
            ImageAdapterError: as :meth:`decode_image`.
        """
        if not is_compressed(msg):
            image_view(msg, self.max_image_pixels)

    def decode_image(self, msg: Any) -> tuple[np.ndarray, np.ndarray]:
        """Rectified uint8 RGB (H, W, 3), C-contiguous, and its ``K_33`` (px).

        Without lens distortion the array may be a view of the message buffer.

        Raises:
            NoCameraInfoError: no CameraInfo was set yet.
            ImageAdapterError: unknown encoding, zero size, bad step, truncated
                data (checked first: a malformed image is refused for what it is).
            CameraInfoAdapterError(SIZE_MISMATCH): the image size differs from the CameraInfo's.
        """
        undistorter = self._current
        if undistorter is None:
            raise NoCameraInfoError(
                f"Image (frame_id={getattr(msg.header, 'frame_id', '?')!r}) arrived before any usable CameraInfo"
            )
        if is_compressed(msg):  # JPEG / PNG
            rgb_hw3 = compressed_to_rgb(msg)
            check_image_matches_info(
                SimpleNamespace(height=rgb_hw3.shape[0], width=rgb_hw3.shape[1]), undistorter.intrinsics
            )
        else:
            rgb_hw3 = image_to_rgb(msg, self.max_image_pixels)
            check_image_matches_info(msg, undistorter.intrinsics)
        rgb_hw3 = undistorter(np.ascontiguousarray(rgb_hw3))
        return rgb_hw3, undistorter.intrinsics.K_33.copy()

    # -- poses ------------------------------------------------------------------

    def decode_pose(self, msg: Any) -> np.ndarray:
        """Camera-to-world (4, 4) float64, metres; all NaN when the message marks tracking loss.

        Raises:
            PoseAdapterError: not a message of ``pose_type`` (UNKNOWN_MESSAGE),
                zero-norm or non-finite quaternion with a finite position (BAD_QUATERNION).
        """
        try:
            return pose_to_matrix(msg, self.pose_type, self.child_T_cam, self.body_to_optical)
        except PoseAdapterError as err:
            if err.reason is BadInputReason.NONFINITE_POSE:
                return np.full((4, 4), np.nan)
            raise


def is_tracking_loss(world_T_cam: np.ndarray) -> bool:
    """True for the all-NaN (any non-finite) pose that :meth:`FrameDecoder.decode_pose` gives on tracking loss."""
    return not bool(np.all(np.isfinite(world_T_cam)))


# -- stamp order ------------------------------------------------------------------


class StampCheck(enum.Enum):
    """What :meth:`StampOrder.check` made of a header stamp."""

    IN_ORDER = "in_order"  # after the previous stamp (or the first one): accepted
    BACKWARDS = "backwards"  # not after the previous stamp: refused (BadInputReason.STAMP_BACKWARDS)
    CLOCK_RESET = "clock_reset"  # back by more than max_gap_s: a new timeline, accepted


class StampOrder:
    """Checks that the header stamps of one message stream go forwards (int ns).

    Args:
        max_gap_s: a stamp further back than this (s) is a clock reset (bag
            loop, restarted driver) rather than a stale message.
        strict: refuse a stamp equal to the previous one too (images);
            poses may repeat a stamp (a corrected estimate).
    """

    def __init__(self, max_gap_s: float, strict: bool = True) -> None:
        if not max_gap_s > 0:
            raise ValueError(f"StampOrder max_gap_s={max_gap_s} must be > 0 s")
        self.max_gap_ns = int(round(float(max_gap_s) * 1e9))
        self.strict = bool(strict)
        self.last_ns: int | None = None
        """The newest accepted stamp (ns), None before the first or after :meth:`clear`."""

    def check(self, stamp_ns: int) -> StampCheck:
        """Classify ``stamp_ns`` against the previous accepted stamp; an accepted one becomes ``last_ns``."""
        stamp_ns, last = int(stamp_ns), self.last_ns
        if last is None or stamp_ns > last or (stamp_ns == last and not self.strict):
            self.last_ns = stamp_ns
            return StampCheck.IN_ORDER
        if last - stamp_ns > self.max_gap_ns:
            self.last_ns = stamp_ns
            return StampCheck.CLOCK_RESET
        return StampCheck.BACKWARDS

    def clear(self) -> None:
        """Forget the previous stamp (the next one is accepted whatever it is)."""
        self.last_ns = None
