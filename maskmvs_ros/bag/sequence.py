"""The sequence-bag format: posed RGB-D frames as a rosbag2 mcap bag (written with :class:`BagWriter`).

A sequence bag (:func:`write_sequence_bag`) holds, under a namespace
(default ``/camera``): ``image_raw`` (sensor_msgs/msg/Image rgb8),
``camera_info`` (sensor_msgs/msg/CameraInfo, plumb_bob, no distortion),
``pose`` (geometry_msgs/msg/PoseStamped, header.frame_id = world frame, the
camera optical frame's pose in the world, metres) and ``depth_gt`` (32FC1
metres, NaN invalid; only when frames carry depth). Every header stamp and
every log time equals the frame stamp.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maskmvs_ros.bag.writer import BagWriter
from maskmvs_ros.errors import BagError, DataError, MaskMVSError
from maskmvs_ros.msgs.camera_info import camera_info_from_K
from maskmvs_ros.msgs.flavours import make_header, rosbags_types
from maskmvs_ros.msgs.image import depth_to_image, image_from_numpy
from maskmvs_ros.msgs.pose import pose_stamped_from_matrix
from maskmvs_ros.types import SequenceFrame

__all__ = ["SequenceTopics", "write_sequence_bag"]


@dataclass(frozen=True)
class SequenceTopics:
    """Topic names of a sequence bag under ``namespace`` (e.g. ``/camera``)."""

    namespace: str = "/camera"

    @property
    def image(self) -> str:
        """sensor_msgs/msg/Image, rgb8."""
        return f"{self.namespace.rstrip('/')}/image_raw"

    @property
    def camera_info(self) -> str:
        """sensor_msgs/msg/CameraInfo."""
        return f"{self.namespace.rstrip('/')}/camera_info"

    @property
    def pose(self) -> str:
        """geometry_msgs/msg/PoseStamped, camera-to-world (world frame header)."""
        return f"{self.namespace.rstrip('/')}/pose"

    @property
    def depth(self) -> str:
        """sensor_msgs/msg/Image, 32FC1 metres, NaN invalid."""
        return f"{self.namespace.rstrip('/')}/depth_gt"


IMAGE_TYPE = "sensor_msgs/msg/Image"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"


def _check_frame(index: int, frame: SequenceFrame) -> None:
    """DataError naming the field unless the frame has the shapes write_sequence_bag needs."""
    where = f"frame {index} (stamp_ns={frame.stamp_ns!r})"
    image = np.asarray(frame.image_hw3)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise DataError(f"{where}: image_hw3 must be uint8 (H, W, 3), got {image.dtype} {image.shape}")
    if np.shape(frame.K_33) != (3, 3):
        raise DataError(f"{where}: K_33 must be (3, 3), got shape {np.shape(frame.K_33)}")
    if np.shape(frame.world_T_cam) != (4, 4):
        raise DataError(f"{where}: world_T_cam must be (4, 4), got shape {np.shape(frame.world_T_cam)}")
    if frame.depth_hw is not None and np.shape(frame.depth_hw) != image.shape[:2]:
        raise DataError(f"{where}: depth_hw shape {np.shape(frame.depth_hw)} differs from image {image.shape[:2]}")
    if not isinstance(frame.stamp_ns, (int, np.integer)) or frame.stamp_ns < 0:
        raise DataError(f"{where}: stamp_ns must be an int >= 0 ns")


def write_sequence_bag(
    path: str | Path,
    frames: Iterable[SequenceFrame],
    overwrite: bool = False,
    frame_id: str = "camera_optical_frame",
    world_frame: str = "world",
    namespace: str = "/camera",
    progress: Callable[[int], object] | None = None,
    compress: bool = False,
) -> int:
    """Write posed RGB-D frames to a rosbag2 mcap bag at ``path``; return the frame count.

    Topics are those of :class:`SequenceTopics` (module docstring). A frame
    whose ``world_T_cam`` has a non-finite entry (tracking lost) gets no pose
    message; its image, camera_info and depth are still written. The output
    is atomic and deterministic (see :class:`BagWriter`); on Ctrl-C the
    frames written so far are kept (the last one possibly without all its
    topics) and the interrupt propagates.

    Args:
        path: bag directory to create.
        frames: the frames, in stamp order (consumed lazily).
        overwrite: replace an existing ``path``.
        frame_id: camera optical frame id of image, camera_info and depth headers.
        world_frame: frame id of the pose header.
        namespace: topic prefix.
        progress: called with 1 after each frame (e.g. ``tqdm.update``).
        compress: zstd-compress the mcap chunks.
    """
    topics = SequenceTopics(namespace)
    count = 0
    with BagWriter(path, overwrite=overwrite, compress=compress) as bag:
        types = rosbags_types(bag.typestore)
        bag.add_topic(topics.image, IMAGE_TYPE)
        bag.add_topic(topics.camera_info, CAMERA_INFO_TYPE)
        bag.add_topic(topics.pose, POSE_TYPE)
        for index, frame in enumerate(frames):
            _check_frame(index, frame)
            stamp_ns = int(frame.stamp_ns)
            header = make_header(stamp_ns, frame_id, types)
            height, width = frame.image_hw3.shape[:2]
            try:
                image = image_from_numpy(frame.image_hw3, "rgb8", header, types)
                info = camera_info_from_K(frame.K_33, width, height, header, types)
                messages = [(topics.image, image), (topics.camera_info, info)]
                if np.all(np.isfinite(frame.world_T_cam)):
                    pose_header = make_header(stamp_ns, world_frame, types)
                    pose = pose_stamped_from_matrix(frame.world_T_cam, pose_header, types)
                    messages.append((topics.pose, pose))
                if frame.depth_hw is not None:
                    if topics.depth not in bag.counts:
                        bag.add_topic(topics.depth, IMAGE_TYPE)
                    messages.append((topics.depth, depth_to_image(frame.depth_hw, header, types)))
            except BagError:
                raise
            except MaskMVSError as err:
                raise DataError(f"frame {index} (stamp_ns={stamp_ns}): {err}") from err
            for topic, msg in messages:
                bag.write(topic, stamp_ns, msg)
            count += 1
            if progress is not None:
                progress(1)
    return count
