"""ROS message <-> numpy adapters shared by the node and the replay harness.

Readers duck-type their input, so they work on rclpy messages and on the
rosbags dataclasses that replay decodes alike. Builders take a
:class:`MessageTypes` (:func:`rclpy_types` or :func:`rosbags_types`) naming
the classes to build. Importing this package does not import rclpy.

Bad input raises an :class:`AdapterError` subclass whose ``reason`` is a
:class:`BadInputReason`.
"""

from msg_adapters.camera_info import (
    DistortionModel,
    Intrinsics,
    Undistorter,
    camera_info_from_K,
    camera_info_to_intrinsics,
    check_image_matches_info,
)
from msg_adapters.errors import (
    AdapterError,
    BadInputReason,
    CameraInfoAdapterError,
    ImageAdapterError,
    PoseAdapterError,
    QuaternionNormWarning,
)
from msg_adapters.flavours import (
    Flavour,
    MessageTypes,
    copy_header,
    make_header,
    rclpy_types,
    rosbags_types,
    stamp_ns,
)
from msg_adapters.image import (
    ENCODINGS,
    depth_to_image,
    image_from_numpy,
    image_to_depth,
    image_to_numpy,
    image_to_rgb,
    image_view,
    make_image,
)
from msg_adapters.pose import (
    BODY_T_OPTICAL,
    PoseType,
    detect_pose_type,
    matrix_from_xyz_quat,
    matrix_to_quaternion,
    pose_stamped_from_matrix,
    pose_to_matrix,
    quaternion_to_matrix,
    transform_stamped_from_matrix,
)

__all__ = [
    "AdapterError",
    "BadInputReason",
    "BODY_T_OPTICAL",
    "CameraInfoAdapterError",
    "DistortionModel",
    "ENCODINGS",
    "Flavour",
    "ImageAdapterError",
    "Intrinsics",
    "MessageTypes",
    "PoseAdapterError",
    "PoseType",
    "QuaternionNormWarning",
    "Undistorter",
    "camera_info_from_K",
    "camera_info_to_intrinsics",
    "check_image_matches_info",
    "copy_header",
    "depth_to_image",
    "detect_pose_type",
    "image_from_numpy",
    "image_to_depth",
    "image_to_numpy",
    "image_to_rgb",
    "image_view",
    "make_header",
    "make_image",
    "matrix_from_xyz_quat",
    "matrix_to_quaternion",
    "pose_stamped_from_matrix",
    "pose_to_matrix",
    "quaternion_to_matrix",
    "rclpy_types",
    "rosbags_types",
    "stamp_ns",
    "transform_stamped_from_matrix",
]
