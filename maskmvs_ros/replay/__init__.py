"""Offline replay of bags through the live node's frame pipeline (``maskmvs replay``, ``maskmvs demo``).

* :mod:`~maskmvs_ros.replay.harness`: the loop (:class:`ReplayHarness`), bag in, bag out.
* :class:`~maskmvs_ros.msgs.tf_buffer.TfBuffer` (re-exported): the ROS-free TF buffer that ``--pose-from-tf`` and
  the node share.
* :mod:`~maskmvs_ros.replay.report`: metrics per frame, averaged, by depth bin, oracle median.
* :mod:`~maskmvs_ros.replay.preview`: PNG strips, contact sheet, error-vs-depth plot
  (imported on demand: it loads matplotlib).
"""

from maskmvs_ros.msgs.tf_buffer import TfBuffer, TfLookup, TfRefusal
from maskmvs_ros.replay.harness import (
    BadMessage,
    FrameOutcome,
    ReplayHarness,
    ReplayOptions,
    ReplayResult,
    output_topics,
)
from maskmvs_ros.replay.report import MetricsCollector, build_report, format_table, write_json

__all__ = [
    "BadMessage",
    "FrameOutcome",
    "MetricsCollector",
    "ReplayHarness",
    "ReplayOptions",
    "ReplayResult",
    "TfBuffer",
    "TfLookup",
    "TfRefusal",
    "build_report",
    "format_table",
    "output_topics",
    "write_json",
]
