"""Plane-sweep geometry: relative poses, planar homographies and batched warping."""

from maskmvs_ros.geometry.poses import check_pose, invert_pose, relative_pose, scale_intrinsics
from maskmvs_ros.geometry.warp import plane_homographies, warp_to_planes

__all__ = [
    "check_pose",
    "invert_pose",
    "relative_pose",
    "scale_intrinsics",
    "plane_homographies",
    "warp_to_planes",
]
