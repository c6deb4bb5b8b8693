"""ROS message <-> numpy adapters: the public face of :mod:`maskmvs_ros.msgs` (everything is re-exported).

Importing this package imports neither rclpy nor torch. The dependency runs one way:
``msg_adapters`` -> ``maskmvs_ros.msgs``, and nothing in ``maskmvs_ros`` imports ``msg_adapters``.
"""

from maskmvs_ros.msgs import *  # noqa: F403
from maskmvs_ros.msgs import __all__  # noqa: F401
