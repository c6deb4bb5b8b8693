"""Plane-sweep geometry: relative poses (:mod:`.poses`, numpy) and plane homographies, batched warping (:mod:`.warp`).

Only the pose helpers are re-exported here, so that importing them (the message adapters do) does not load torch.
"""

from maskmvs_ros.core.geometry.poses import check_pose, invert_pose, relative_pose, scale_intrinsics

__all__ = [
    "check_pose",
    "invert_pose",
    "relative_pose",
    "scale_intrinsics",
]
