"""The ROS-free estimator: networks, geometry, planes, methods, model, estimator, device, precision, metrics."""
