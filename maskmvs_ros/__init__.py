"""maskmvs_ros: live multi-view metric depth (MaskMVS, Hou et al. SCIA 2019) for ROS 2.

The core (networks, geometry, planes, estimator, metrics, synthetic data,
replay and training) is ROS-free and never imports rclpy. ROS lives only in
:mod:`maskmvs_ros.node` and the top-level :mod:`msg_adapters` package.
"""

__version__ = "0.1.0"
