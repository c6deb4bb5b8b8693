"""Depth methods behind the one estimator: the MaskMVS networks and a classical plane sweep."""

from maskmvs_ros.core.methods.base import DepthMethod, MethodOutput
from maskmvs_ros.core.methods.maskmvs import MaskMVSMethod
from maskmvs_ros.core.methods.planesweep import PlaneSweepMethod

__all__ = ["DepthMethod", "MethodOutput", "MaskMVSMethod", "PlaneSweepMethod"]
