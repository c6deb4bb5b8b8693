"""Message-class namespaces, so one builder serves rclpy and rosbags.

The live node builds rclpy messages; the replay writer builds the rosbags
dataclasses it serialises into a bag. Both go through the same builders,
which take a :class:`MessageTypes` naming the classes to instantiate.

The builders always pass every field (rosbags dataclasses have no defaults)
and pack sequence fields in the form each flavour wants: rclpy takes
``array.array`` for unbounded sequences (assigning a numpy array or a list
to an rclpy ``uint8[]`` field costs tens of ms per VGA image), rosbags takes
numpy arrays. :meth:`MessageTypes.uint8_data` and
:meth:`MessageTypes.float64_data` do that packing.

Neither function here imports rclpy; :func:`rclpy_types` imports only the
rosidl message modules, lazily.
"""

from __future__ import annotations

import array
import enum
import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "Flavour",
    "MessageTypes",
    "rclpy_types",
    "rosbags_types",
    "make_header",
    "stamp_ns",
    "copy_header",
]

_NS_PER_S = 1_000_000_000


class Flavour(enum.Enum):
    """Which message implementation a :class:`MessageTypes` holds."""

    RCLPY = "rclpy"
    ROSBAGS = "rosbags"


@dataclass(frozen=True)
class MessageTypes:
    """The message classes the builders instantiate, for one flavour."""

    flavour: Flavour
    Header: Any
    Time: Any
    Image: Any
    CameraInfo: Any
    RegionOfInterest: Any
    PointCloud2: Any
    PointField: Any
    PoseStamped: Any
    PoseWithCovarianceStamped: Any
    PoseWithCovariance: Any
    Pose: Any
    Point: Any
    Quaternion: Any
    TransformStamped: Any
    Transform: Any
    Vector3: Any
    Odometry: Any
    TwistWithCovariance: Any
    Twist: Any
    CompressedImage: Any

    def uint8_data(self, buffer: Any) -> Any:
        """Pack a bytes-like object or numpy array into a ``uint8[]`` field value.

        One memcpy for rclpy (``array.array('B')``). For rosbags the result is a
        flat uint8 *view* of a C-contiguous numpy input (no copy): the message
        then shares memory with it, so serialise before reusing the array.
        """
        if isinstance(buffer, np.ndarray):
            flat_u8 = np.ascontiguousarray(buffer).reshape(-1).view(np.uint8)
        else:
            flat_u8 = np.frombuffer(buffer, dtype=np.uint8)
        if self.flavour is Flavour.RCLPY:
            packed = array.array("B")
            packed.frombytes(flat_u8.data)
            return packed
        return flat_u8

    def float64_data(self, values: Any, fixed_size: bool) -> Any:
        """Pack numbers into a ``float64[]`` (unbounded) or ``float64[N]`` field value."""
        flat_f8 = np.asarray(values, dtype=np.float64).reshape(-1)
        if self.flavour is Flavour.RCLPY and not fixed_size:
            return array.array("d", flat_f8.tobytes())
        return flat_f8.copy()


def rclpy_types() -> MessageTypes:
    """The rosidl-generated Python classes used by rclpy (no ``rclpy.init`` needed)."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import (
        Point,
        Pose,
        PoseStamped,
        PoseWithCovariance,
        PoseWithCovarianceStamped,
        Quaternion,
        Transform,
        TransformStamped,
        Twist,
        TwistWithCovariance,
        Vector3,
    )
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2, PointField, RegionOfInterest
    from std_msgs.msg import Header

    return MessageTypes(
        flavour=Flavour.RCLPY,
        Header=Header,
        Time=Time,
        Image=Image,
        CameraInfo=CameraInfo,
        RegionOfInterest=RegionOfInterest,
        PointCloud2=PointCloud2,
        PointField=PointField,
        PoseStamped=PoseStamped,
        PoseWithCovarianceStamped=PoseWithCovarianceStamped,
        PoseWithCovariance=PoseWithCovariance,
        Pose=Pose,
        Point=Point,
        Quaternion=Quaternion,
        TransformStamped=TransformStamped,
        Transform=Transform,
        Vector3=Vector3,
        Odometry=Odometry,
        TwistWithCovariance=TwistWithCovariance,
        Twist=Twist,
        CompressedImage=CompressedImage,
    )


@functools.lru_cache(maxsize=1)
def _default_typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def rosbags_types(typestore: Any = None) -> MessageTypes:
    """The rosbags dataclasses of ``typestore`` (default: ROS 2 Jazzy)."""
    store = _default_typestore() if typestore is None else typestore
    t = store.types
    return MessageTypes(
        flavour=Flavour.ROSBAGS,
        Header=t["std_msgs/msg/Header"],
        Time=t["builtin_interfaces/msg/Time"],
        Image=t["sensor_msgs/msg/Image"],
        CameraInfo=t["sensor_msgs/msg/CameraInfo"],
        RegionOfInterest=t["sensor_msgs/msg/RegionOfInterest"],
        PointCloud2=t["sensor_msgs/msg/PointCloud2"],
        PointField=t["sensor_msgs/msg/PointField"],
        PoseStamped=t["geometry_msgs/msg/PoseStamped"],
        PoseWithCovarianceStamped=t["geometry_msgs/msg/PoseWithCovarianceStamped"],
        PoseWithCovariance=t["geometry_msgs/msg/PoseWithCovariance"],
        Pose=t["geometry_msgs/msg/Pose"],
        Point=t["geometry_msgs/msg/Point"],
        Quaternion=t["geometry_msgs/msg/Quaternion"],
        TransformStamped=t["geometry_msgs/msg/TransformStamped"],
        Transform=t["geometry_msgs/msg/Transform"],
        Vector3=t["geometry_msgs/msg/Vector3"],
        Odometry=t["nav_msgs/msg/Odometry"],
        TwistWithCovariance=t["geometry_msgs/msg/TwistWithCovariance"],
        Twist=t["geometry_msgs/msg/Twist"],
        CompressedImage=t["sensor_msgs/msg/CompressedImage"],
    )


def make_header(stamp_ns: int, frame_id: str, types: MessageTypes) -> Any:
    """A ``std_msgs/Header`` with the stamp given in integer nanoseconds."""
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
    return types.Header(stamp=types.Time(sec=sec, nanosec=nanosec), frame_id=str(frame_id))


def stamp_ns(header_or_stamp: Any) -> int:
    """Integer nanoseconds of a ``Header`` or a ``builtin_interfaces/Time``."""
    stamp = getattr(header_or_stamp, "stamp", header_or_stamp)
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def copy_header(header: Any, types: MessageTypes) -> Any:
    """A new header of flavour ``types`` with the stamp and frame_id of ``header``."""
    return make_header(stamp_ns(header), header.frame_id, types)
