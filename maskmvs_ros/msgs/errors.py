"""Errors of the message adapters.

Every bad message raises one :class:`AdapterError` subclass. Each carries a
``reason`` (a :class:`BadInputReason`) so the node can count dropped messages
by kind, and a message that names the offending field and its value.
"""

from __future__ import annotations

import enum

from maskmvs_ros.errors import MaskMVSError

__all__ = [
    "BadInputReason",
    "AdapterError",
    "ImageAdapterError",
    "CameraInfoAdapterError",
    "PoseAdapterError",
    "QuaternionNormWarning",
]


class BadInputReason(enum.Enum):
    """Why a message was refused."""

    UNKNOWN_ENCODING = "unknown_encoding"
    TRUNCATED_DATA = "truncated_data"
    BAD_STEP = "bad_step"
    ZERO_SIZE = "zero_size"
    BAD_ARRAY = "bad_array"
    BAD_INTRINSICS = "bad_intrinsics"
    UNSUPPORTED_DISTORTION = "unsupported_distortion"
    SIZE_MISMATCH = "size_mismatch"
    NONFINITE_POSE = "nonfinite_pose"
    BAD_QUATERNION = "bad_quaternion"
    UNKNOWN_MESSAGE = "unknown_message"
    TOO_LARGE = "too_large"  # more pixels / points than max_image_pixels (refused before allocating)
    STAMP_BACKWARDS = "stamp_backwards"  # header stamp older than the previous message's (node-side check)


class AdapterError(MaskMVSError):
    """A ROS message (or array to be packed into one) cannot be converted.

    Attributes:
        reason: the kind of bad input, for drop counters.
    """

    def __init__(self, message: str, reason: BadInputReason) -> None:
        super().__init__(message)
        self.reason = reason

    def __reduce__(self):  # picklable across processes (e.g. data-loader workers)
        return (type(self), (str(self), self.reason))


class ImageAdapterError(AdapterError):
    """A ``sensor_msgs/Image`` (or a numpy image to pack) is unusable."""


class CameraInfoAdapterError(AdapterError):
    """A ``sensor_msgs/CameraInfo`` is unusable or does not fit its image."""


class PoseAdapterError(AdapterError):
    """A pose, odometry or transform message is unusable."""


class QuaternionNormWarning(UserWarning):
    """A quaternion was off unit norm by more than the tolerance and was normalised."""
