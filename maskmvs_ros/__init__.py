"""maskmvs_ros: live multi-view metric depth (MaskMVS, Hou et al. SCIA 2019) for ROS 2.

Layers, each importing only the ones above it in this list (``test/test_layers.py`` checks it):

- ``errors``, ``types``, ``atomic``, ``yamlio``: the base (exceptions, frame records, atomic writes, YAML);
- ``core/``: networks, geometry, planes, methods, model, estimator, device, precision, metrics;
- ``stream/``: pose buffer, keyframes, pipeline, worker helpers, diagnostics, node parameters;
- ``msgs/``: ROS message adapters, the TF buffer and the ingest rules shared by node and replay
  (public face: the top-level :mod:`msg_adapters`);
- ``bag/``, ``data/`` (datasets, synthetic), ``replay/``, ``training/``, ``cli/`` (with bench);
- ``node.py``: the ROS 2 node, the only module that imports rclpy at import time.
"""

__version__ = "0.1.0"
