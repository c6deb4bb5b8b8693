"""MaskNet and DispNet (paper Sec. 3.2 and 3.3)."""

from maskmvs_ros.core.networks.dispnet import DispNet
from maskmvs_ros.core.networks.masknet import MaskNet

__all__ = ["MaskNet", "DispNet"]
