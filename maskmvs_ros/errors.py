"""The one exception hierarchy of maskmvs_ros.

Every error the package raises on purpose derives from :class:`MaskMVSError`,
with one subclass per layer. Messages name the offending field and its value.
"""

from __future__ import annotations

__all__ = [
    "MaskMVSError",
    "ConfigError",
    "GeometryError",
    "EstimatorError",
    "WeightsError",
    "DeviceError",
    "DataError",
    "BagError",
    "DeprecatedParameterWarning",
]


class MaskMVSError(Exception):
    """Base class of every deliberate maskmvs_ros error."""


class ConfigError(MaskMVSError):
    """A configuration value (YAML, CLI flag or ROS parameter) is invalid."""


class GeometryError(MaskMVSError):
    """A pose, intrinsics matrix or image size is unusable."""


class EstimatorError(MaskMVSError):
    """An estimator call was given inputs it cannot work with."""


class WeightsError(MaskMVSError):
    """A weights file is missing, corrupt, or does not fit the model config."""


class DeviceError(MaskMVSError):
    """The requested compute device is not available."""


class DataError(MaskMVSError):
    """A dataset folder or synthetic-data request is invalid."""


class BagError(MaskMVSError):
    """A rosbag2 / mcap file is missing, corrupt, or lacks a required topic."""


class DeprecatedParameterWarning(FutureWarning):
    """A parameter was given under its old name (``maskmvs_ros.stream.params.RENAMED``).

    A FutureWarning, so that it shows by default (DeprecationWarning is hidden outside ``__main__``).
    """
