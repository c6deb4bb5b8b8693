"""The frame stream, ROS-free: pose buffer, keyframes, pipeline, worker helpers, diagnostics, node parameters."""
