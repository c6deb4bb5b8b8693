"""Dataset readers: TUM RGB-D, 7-Scenes and generic posed RGB-D folders.

Each reader has a ``load_*`` function returning a lazy, indexable, iterable
:class:`FrameSequence` of :class:`~maskmvs_ros.types.SequenceFrame` (uint8
RGB, float32 depth in metres with NaN invalid, K in px, camera-to-world pose
in metres). Each accepts ``frames=slice(...)`` and ``size=(h, w)``. ``maskmvs convert`` turns them
into rosbag2 bags.
"""

from maskmvs_ros.data.datasets.common import FrameRecord, FrameSequence, parse_frame_slice
from maskmvs_ros.data.datasets.generic import PoseFormat, load_generic
from maskmvs_ros.data.datasets.sevenscenes import load_sevenscenes
from maskmvs_ros.data.datasets.tum import load_tum

__all__ = [
    "FrameRecord",
    "FrameSequence",
    "PoseFormat",
    "load_generic",
    "load_sevenscenes",
    "load_tum",
    "parse_frame_slice",
]
