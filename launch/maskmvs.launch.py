r"""Launch maskmvs_node with the shipped parameters (``ros2 launch maskmvs_ros maskmvs.launch.py``).

Arguments: ``namespace``; the input topics ``image`` (``<image>/compressed`` too, for
``image_transport: compressed``), ``camera_info`` and ``pose``; ``params_file`` (default: the installed
``config/maskmvs.yaml``, whose ``/**:`` section applies under any namespace); ``use_sim_time`` (true when
replaying a bag with ``--clock``). Outputs stay relative to the namespace: ``depth/image_rect``,
``depth/camera_info``, ``confidence/image_rect``, ``confidence/camera_info``, ``depth/points``.

Example::

    ros2 launch maskmvs_ros maskmvs.launch.py namespace:=camera image:=/camera/color/image_raw \
        camera_info:=/camera/color/camera_info pose:=/orb_slam3/camera_pose
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = "maskmvs_ros"


def generate_launch_description() -> LaunchDescription:
    """The maskmvs_node with its params file and topic remappings."""
    default_params = os.path.join(get_package_share_directory(PACKAGE), "config", "maskmvs.yaml")
    image = LaunchConfiguration("image")
    arguments = [
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the node and its outputs"),
        DeclareLaunchArgument("image", default_value="image", description="input image topic (Image)"),
        DeclareLaunchArgument("camera_info", default_value="camera_info", description="input CameraInfo topic"),
        DeclareLaunchArgument("pose", default_value="pose", description="input camera pose topic (pose_type)"),
        DeclareLaunchArgument("params_file", default_value=default_params, description="ROS 2 parameters YAML"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="use /clock (bag replay)"),
    ]
    node = Node(
        package=PACKAGE,
        executable="maskmvs_node",
        name="maskmvs_node",
        namespace=LaunchConfiguration("namespace"),
        parameters=[LaunchConfiguration("params_file"), {"use_sim_time": LaunchConfiguration("use_sim_time")}],
        remappings=[
            ("image", image),
            ("image/compressed", [image, "/compressed"]),
            ("camera_info", LaunchConfiguration("camera_info")),
            ("pose", LaunchConfiguration("pose")),
        ],
        output="screen",
    )
    return LaunchDescription([*arguments, node])
