"""rosbag2 / mcap input and output.

* :func:`open_bag` reads rosbag2 folders (sqlite3 or mcap), single ``.db3`` /
  ``.mcap`` files and plain mcap files, yielding rosbags dataclasses.
* :class:`BagWriter` writes rosbag2 mcap bags atomically and deterministically.
* :func:`write_sequence_bag` writes posed RGB-D frames as image, camera_info,
  pose and ground-truth depth topics (:class:`SequenceTopics`).
"""

from maskmvs_ros.bag.qos import BagQos, offered_qos
from maskmvs_ros.bag.reader import open_bag
from maskmvs_ros.bag.sequence import SequenceTopics, write_sequence_bag
from maskmvs_ros.bag.source import BagMessage, BagSource, describe_topics
from maskmvs_ros.bag.writer import INTERRUPTED_KEY, BagWriter

__all__ = [
    "INTERRUPTED_KEY",
    "BagMessage",
    "BagQos",
    "BagSource",
    "BagWriter",
    "SequenceTopics",
    "describe_topics",
    "open_bag",
    "offered_qos",
    "write_sequence_bag",
]
