"""Offered-QoS presets recorded with each bag topic (what ``ros2 bag play`` will offer).

The profiles are written in the form ``ros2 bag record`` uses on Jazzy
(rosbag2 metadata version 9): enum names in lower case and infinite
durations as ``sec: 9223372036, nsec: 854775807`` (RMW_DURATION_INFINITE).
"""

from __future__ import annotations

import enum

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

__all__ = ["BagQos", "INFINITE", "offered_qos"]

INFINITE = QosTime(9223372036, 854775807)
"""RMW_DURATION_INFINITE as ``ros2 bag record`` writes it (sec, nsec)."""


class BagQos(enum.Enum):
    """Offered QoS presets for recorded topics."""

    RELIABLE = "reliable"
    """reliable, volatile, keep_last 10: the default for data topics."""
    SENSOR_DATA = "sensor_data"
    """best_effort, volatile, keep_last 5 (rclpy's qos_profile_sensor_data)."""
    LATCHED = "latched"
    """reliable, transient_local, keep_last 1: for static topics."""


def offered_qos(preset: BagQos = BagQos.RELIABLE, depth: int | None = None) -> Qos:
    """The rosbags :class:`Qos` of a preset, optionally with another history depth."""
    reliability, durability, default_depth = {
        BagQos.RELIABLE: (QosReliability.RELIABLE, QosDurability.VOLATILE, 10),
        BagQos.SENSOR_DATA: (QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5),
        BagQos.LATCHED: (QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1),
    }[preset]
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=default_depth if depth is None else int(depth),
        reliability=reliability,
        durability=durability,
        deadline=INFINITE,
        lifespan=INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=INFINITE,
        avoid_ros_namespace_conventions=False,
    )
