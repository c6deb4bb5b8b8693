"""Temporal depth fusion: each estimate averaged with the recent estimates that agree with it (ROS-free).

MaskMVS estimates every frame on its own, from two or three neighbours, so
its errors differ from frame to frame, and consecutive estimates of one
static surface can be averaged. :class:`DepthFusion` keeps the raw
estimates of the last ``frames`` frames as point maps in their own camera
frames. For a new estimate, every pixel's point goes into each kept camera;
the kept point on the pixel it lands on (nearest) comes back into the new
camera, where its depth is that kept frame's estimate of the pixel. The
fused inverse depth is the mean of the new one and of those kept ones
within ``tolerance`` of it (relative, in inverse depth). Everything else, a
moving object, a surface seen for the first time, an occluded one, keeps
the new estimate. The static-scene assumption is the one the plane sweep
makes already.

Units: depth in metres, intrinsics in pixels (skew included), poses
camera-to-world (the camera optical frame in a fixed world frame), metres.
The transforms between cameras are composed in float64, so the distance
from the world origin costs no precision.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from maskmvs_ros.errors import EstimatorError

__all__ = ["DepthFusion"]

_CHUNK = 8
"""Kept frames compared at once: bounds the temporaries to 8 x 4 x H x W floats."""


@dataclass(frozen=True)
class _Kept:
    """One kept raw estimate: its points (4, H*W: x, y, z in m in its camera frame, then 1 where valid)."""

    points_4n: torch.Tensor
    K_33: np.ndarray
    world_T_cam: np.ndarray


def _camera_points(depth_hw: torch.Tensor, K_33: np.ndarray) -> torch.Tensor:
    """(4, H * W) float32: the points (m) of a depth map (m) in its camera frame, then 1 where depth > 0 (else 0)."""
    h, w = depth_hw.shape
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    pix_3n = torch.stack([u.reshape(-1), v.reshape(-1), torch.ones(h * w, dtype=torch.float64)])
    rays_3n = (torch.from_numpy(np.linalg.inv(K_33)) @ pix_3n).float()  # z = 1
    d_n = depth_hw.reshape(-1)
    valid_n = torch.isfinite(d_n) & (d_n > 0)
    return torch.cat([rays_3n * torch.where(valid_n, d_n, 0.0), valid_n.float().unsqueeze(0)])


class DepthFusion:
    """Averages each depth map with those of the last ``frames`` raw estimates that agree with it.

    Args:
        frames: raw estimates kept (>= 1).
        tolerance: largest relative inverse-depth difference
            ``|1/d_kept - 1/d_new| / (1/d_new)`` of a kept estimate that is averaged in (> 0).
    """

    def __init__(self, frames: int, tolerance: float) -> None:
        if frames < 1:
            raise EstimatorError(f"fusion frames: need >= 1, got {frames}")
        if not tolerance > 0:
            raise EstimatorError(f"fusion tolerance: need > 0, got {tolerance}")
        self.frames = int(frames)
        self.tolerance = float(tolerance)
        self._kept: deque[_Kept] = deque(maxlen=self.frames)

    def __len__(self) -> int:
        """How many raw estimates are kept."""
        return len(self._kept)

    def reset(self) -> None:
        """Forget the kept estimates (tracking lost or a pose jump: the poses no longer chain)."""
        self._kept.clear()

    def fuse(self, depth_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
        """The fused float32 depth (m) of a new raw estimate, which is then kept.

        Args:
            depth_hw: the new estimate, m; pixels that are not finite and positive stay as they are.
            K_33: its intrinsics, px.
            world_T_cam: its camera-to-world pose, m.
        """
        depth = np.array(depth_hw, dtype=np.float32)  # a copy: the caller's array may be read-only
        if depth.ndim != 2 or depth.size == 0:
            raise EstimatorError(f"fusion depth_hw: expected a non-empty (H, W) map, got shape {depth.shape}")
        K = np.asarray(K_33, dtype=np.float64)
        pose = np.asarray(world_T_cam, dtype=np.float64)
        if self._kept and self._kept[0].points_4n.shape[1] != depth.size:
            self.reset()  # another network size: the kept maps no longer fit
        with torch.inference_mode():
            depth_t = torch.from_numpy(depth)
            X_4n = _camera_points(depth_t, K)
            fused = self._fused(depth_t, X_4n, pose) if self._kept else depth
            self._kept.append(_Kept(X_4n, K.copy(), pose.copy()))
        return fused

    def _fused(self, depth_hw: torch.Tensor, X_4n: torch.Tensor, world_T_cam: np.ndarray) -> np.ndarray:
        h, w = depth_hw.shape
        d_n = depth_hw.reshape(-1)
        inv_new_n = 1.0 / d_n
        inv_sum_n = inv_new_n.clone()
        count_n = torch.ones_like(d_n)
        cam_T_world = np.linalg.inv(world_T_cam)
        kept = list(self._kept)
        for start in range(0, len(kept), _CHUNK):
            part = kept[start : start + _CHUNK]
            n = len(part)
            new_T_kept = cam_T_world @ np.stack([k.world_T_cam for k in part])
            # Every new pixel's point in every kept camera, and the pixel it lands on there.
            KT_f34 = torch.from_numpy(np.stack([k.K_33 for k in part]) @ np.linalg.inv(new_T_kept)[:, :3]).float()
            uvz_f3n = torch.baddbmm(KT_f34[:, :, 3:], KT_f34[:, :, :3], X_4n[:3].expand(n, 3, -1))
            z_fn = uvz_f3n[:, 2]
            u_fn = torch.round(uvz_f3n[:, 0] / z_fn)
            v_fn = torch.round(uvz_f3n[:, 1] / z_fn)
            inside_fn = (z_fn > 1e-6) & (u_fn >= 0) & (u_fn < w) & (v_fn >= 0) & (v_fn < h)  # NaN: False
            index_fn = torch.where(inside_fn, v_fn * w + u_fn, 0.0).long()
            points_f4n = torch.stack([k.points_4n for k in part])
            S_f4n = torch.gather(points_f4n, 2, index_fn.unsqueeze(1).expand(n, 4, h * w))
            # Those kept points' depth in the new camera (m): the third row of new_T_kept.
            row_f31 = torch.from_numpy(new_T_kept[:, 2, :3]).float().unsqueeze(2)
            z_kept_fn = (row_f31 * S_f4n[:, :3]).sum(dim=1) + torch.from_numpy(new_T_kept[:, 2, 3:]).float()
            inv_kept_fn = 1.0 / z_kept_fn
            agree_fn = (
                inside_fn
                & (S_f4n[:, 3] > 0.5)
                & (z_kept_fn > 0)
                & ((inv_kept_fn - inv_new_n).abs() <= self.tolerance * inv_new_n)
            )
            inv_sum_n += torch.where(agree_fn, inv_kept_fn, 0.0).sum(dim=0)
            count_n += agree_fn.sum(dim=0)
        fused_hw = (count_n / inv_sum_n).view(h, w)
        new_ok = torch.isfinite(depth_hw) & (depth_hw > 0)
        return torch.where(new_ok, fused_hw, depth_hw).numpy()
