"""ROS message <-> numpy adapters shared by the node and the replay harness (the public face: :mod:`msg_adapters`).

Readers duck-type their input, so they work on rclpy messages and on the
rosbags dataclasses that replay decodes alike. Builders take a
:class:`MessageTypes` (:func:`rclpy_types` or :func:`rosbags_types`) naming
the classes to build. Importing this package imports neither rclpy nor torch.

Bad input raises an :class:`AdapterError` subclass whose ``reason`` is a
:class:`BadInputReason`. :class:`FrameDecoder` is the one per-frame decoding
path (image + CameraInfo -> rectified RGB and K, pose -> ``world_T_cam``)
that the live node and replay share.

:mod:`~maskmvs_ros.msgs.tf_buffer` and :mod:`~maskmvs_ros.msgs.ingest` (the ingest rules of node and
replay; it loads torch through the pipeline) are imported on their own, not from here.
"""

from maskmvs_ros.msgs.camera_info import (
    DistortionModel,
    Intrinsics,
    Undistorter,
    camera_info_from_K,
    camera_info_to_intrinsics,
    check_image_matches_info,
)
from maskmvs_ros.msgs.compressed import (
    compressed_depth_from_depth,
    compressed_depth_to_depth,
    compressed_from_rgb,
    compressed_to_rgb,
    is_compressed,
)
from maskmvs_ros.msgs.errors import (
    AdapterError,
    BadInputReason,
    CameraInfoAdapterError,
    ImageAdapterError,
    PoseAdapterError,
    QuaternionNormWarning,
)
from maskmvs_ros.msgs.flavours import (
    Flavour,
    MessageTypes,
    copy_header,
    make_header,
    rclpy_types,
    rosbags_types,
    stamp_ns,
)
from maskmvs_ros.msgs.frames import (
    IDENTITY_EXTRINSIC,
    POSE_MSGTYPES,
    FrameDecoder,
    NoCameraInfoError,
    StampCheck,
    StampOrder,
    is_tracking_loss,
)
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
from maskmvs_ros.msgs.pointcloud import XYZ_FIELDS, depth_to_pointcloud, depth_to_points, pointcloud_to_xyz
from maskmvs_ros.msgs.pose import (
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
    "FrameDecoder",
    "IDENTITY_EXTRINSIC",
    "ImageAdapterError",
    "Intrinsics",
    "MessageTypes",
    "NoCameraInfoError",
    "POSE_MSGTYPES",
    "PoseAdapterError",
    "PoseType",
    "QuaternionNormWarning",
    "StampCheck",
    "StampOrder",
    "Undistorter",
    "XYZ_FIELDS",
    "camera_info_from_K",
    "camera_info_to_intrinsics",
    "compressed_depth_from_depth",
    "compressed_depth_to_depth",
    "compressed_from_rgb",
    "compressed_to_rgb",
    "check_image_matches_info",
    "copy_header",
    "depth_to_image",
    "depth_to_pointcloud",
    "depth_to_points",
    "detect_pose_type",
    "image_from_numpy",
    "image_to_depth",
    "image_to_numpy",
    "image_to_rgb",
    "image_view",
    "is_compressed",
    "is_tracking_loss",
    "make_header",
    "make_image",
    "matrix_from_xyz_quat",
    "matrix_to_quaternion",
    "pointcloud_to_xyz",
    "pose_stamped_from_matrix",
    "pose_to_matrix",
    "quaternion_to_matrix",
    "rclpy_types",
    "rosbags_types",
    "stamp_ns",
    "transform_stamped_from_matrix",
]
