"""Fixtures for the message-adapter tests: both message flavours."""

import pytest

from maskmvs_ros.msgs.flavours import MessageTypes, rclpy_types, rosbags_types


@pytest.fixture(params=["rclpy", "rosbags"])
def types(request: pytest.FixtureRequest) -> MessageTypes:
    """The rclpy message classes, then the rosbags ROS 2 Jazzy dataclasses."""
    return rclpy_types() if request.param == "rclpy" else rosbags_types()
