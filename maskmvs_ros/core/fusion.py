"""Temporal depth fusion: each estimate averaged with the recent estimates that agree with it (ROS-free).

MaskMVS estimates every frame on its own, from two or three neighbours, so
its errors differ from frame to frame, and consecutive estimates of one
static surface can be averaged. :class:`DepthFusion` keeps the raw
estimates of the last ``frames`` frames as point maps in the world frame.
For a new estimate, every pixel's point goes into each kept camera; the
kept point on the pixel it lands on (nearest) comes back into the new
camera, where its depth is that kept frame's estimate of the pixel. The
fused inverse depth is the mean of the new one and of those kept ones
within ``tolerance`` of it (relative, in inverse depth). Everything else, a
moving object, a surface seen for the first time, an occluded one, keeps
the new estimate. The static-scene assumption is the one the plane sweep
makes already.

Units: depth in metres, intrinsics in pixels, poses camera-to-world (the
camera optical frame in a fixed world frame), metres.
"""

from __future__ import annotations

import numpy as np
import torch

from maskmvs_ros.errors import EstimatorError

__all__ = ["DepthFusion"]


def _camera_points(depth_hw: torch.Tensor, K_33: np.ndarray) -> torch.Tensor:
    """(3, H * W) float32 points (m) in the camera frame of a depth map (m), NaN where it is not positive."""
    h, w = depth_hw.shape
    d = torch.where(depth_hw > 0, depth_hw, torch.nan).reshape(-1)
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    x = (u.reshape(-1) - float(K_33[0, 2])) / float(K_33[0, 0])
    y = (v.reshape(-1) - float(K_33[1, 2])) / float(K_33[1, 1])
    return torch.stack([x * d, y * d, d])


def _rigid(T_44: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotation (3, 3) and translation (3, 1) of a float64 4x4 transform, as float32 tensors."""
    T = torch.from_numpy(np.ascontiguousarray(T_44, dtype=np.float64)).float()
    return T[:3, :3], T[:3, 3:4]


class DepthFusion:
    """Averages each depth map with those of the last ``frames`` raw estimates that agree with it.

    Args:
        frames: raw estimates kept (>= 1).
        tolerance: largest relative inverse-depth difference
            ``|1/d_kept - 1/d_new| / (1/d_new)`` of a kept estimate that is averaged in (> 0).

    The kept point maps are stored relative to an anchor, the camera position
    of the first frame after a reset, so that float32 keeps millimetres far
    from the world origin.
    """

    def __init__(self, frames: int, tolerance: float) -> None:
        if frames < 1:
            raise EstimatorError(f"fusion frames: need >= 1, got {frames}")
        if not tolerance > 0:
            raise EstimatorError(f"fusion tolerance: need > 0, got {tolerance}")
        self.frames = int(frames)
        self.tolerance = float(tolerance)
        self._points_f4hw: torch.Tensor | None = None  # x, y, z (m, world minus anchor), valid
        self._cam_T_world_f44: list[np.ndarray] = []
        self._K_f33: list[np.ndarray] = []
        self._anchor_m = np.zeros(3)
        self._next = 0

    def __len__(self) -> int:
        """How many raw estimates are kept."""
        return len(self._cam_T_world_f44)

    def reset(self) -> None:
        """Forget the kept estimates (tracking lost or a pose jump: the poses no longer chain)."""
        self._points_f4hw = None
        self._cam_T_world_f44.clear()
        self._K_f33.clear()
        self._next = 0

    def fuse(self, depth_hw: np.ndarray, K_33: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
        """The fused float32 depth (m) of a new raw estimate, which is then kept.

        Args:
            depth_hw: the new estimate, m; pixels that are not finite and positive stay as they are.
            K_33: its intrinsics, px.
            world_T_cam: its camera-to-world pose, m.
        """
        depth = np.asarray(depth_hw, dtype=np.float32)
        if depth.ndim != 2 or depth.size == 0:
            raise EstimatorError(f"fusion depth_hw: expected a non-empty (H, W) map, got shape {depth.shape}")
        K = np.asarray(K_33, dtype=np.float64)
        pose = np.asarray(world_T_cam, dtype=np.float64)
        if self._points_f4hw is not None and self._points_f4hw.shape[-2:] != depth.shape:
            self.reset()  # another network size: the kept maps no longer fit
        with torch.inference_mode():
            depth_t = torch.from_numpy(depth)
            X_3n = _camera_points(torch.nan_to_num(depth_t, nan=0.0, posinf=0.0), K)
            fused = self._fused(depth_t, X_3n, pose) if len(self) else depth.copy()
            self._keep(X_3n, depth.shape, K, pose)
        return fused

    def _fused(self, depth_hw: torch.Tensor, X_3n: torch.Tensor, world_T_cam: np.ndarray) -> np.ndarray:
        assert self._points_f4hw is not None
        h, w = depth_hw.shape
        n = len(self)
        kept_f4hw = self._points_f4hw[:n]
        # Every new pixel's point in every kept camera, and where it lands there.
        R, t = zip(*(_rigid(c @ world_T_cam) for c in self._cam_T_world_f44))
        Y_f3n = torch.baddbmm(torch.stack(t), torch.stack(R), X_3n.expand(n, 3, -1))
        K_f33 = torch.from_numpy(np.stack(self._K_f33)).float()
        z_fn = Y_f3n[:, 2]
        u_fn = torch.round(K_f33[:, 0, 0:1] * Y_f3n[:, 0] / z_fn + K_f33[:, 0, 2:3])
        v_fn = torch.round(K_f33[:, 1, 1:2] * Y_f3n[:, 1] / z_fn + K_f33[:, 1, 2:3])
        inside_fn = (z_fn > 1e-6) & (u_fn >= 0) & (u_fn < w) & (v_fn >= 0) & (v_fn < h)  # NaN: False
        index_fn = torch.where(inside_fn, v_fn * w + u_fn, 0.0).long()
        S_f4n = torch.gather(kept_f4hw.view(n, 4, h * w), 2, index_fn.unsqueeze(1).expand(n, 4, h * w))
        # Those kept points' depth in the new camera (m).
        cam_T_world = np.linalg.inv(world_T_cam)
        row = torch.from_numpy(cam_T_world[2, :3]).float().view(1, 3, 1)
        offset = float(cam_T_world[2, :3] @ self._anchor_m + cam_T_world[2, 3])
        z_kept_fn = (row * S_f4n[:, :3]).sum(dim=1) + offset
        inv_new_n = 1.0 / depth_hw.reshape(-1)
        inv_kept_fn = 1.0 / z_kept_fn
        agree_fn = (
            inside_fn
            & (S_f4n[:, 3] > 0.5)
            & (z_kept_fn > 0)
            & ((inv_kept_fn - inv_new_n).abs() <= self.tolerance * inv_new_n)
        )
        inv_sum_n = inv_new_n + torch.where(agree_fn, inv_kept_fn, 0.0).sum(dim=0)
        fused_hw = ((1.0 + agree_fn.sum(dim=0)) / inv_sum_n).view(h, w)
        new_ok = torch.isfinite(depth_hw) & (depth_hw > 0)
        return torch.where(new_ok, fused_hw, depth_hw).numpy()

    def _keep(self, X_3n: torch.Tensor, hw: tuple[int, ...], K: np.ndarray, world_T_cam: np.ndarray) -> None:
        h, w = hw
        if not len(self):
            self._anchor_m = world_T_cam[:3, 3].copy()
        anchored = world_T_cam.copy()
        anchored[:3, 3] -= self._anchor_m
        R, t = _rigid(anchored)
        P_3n = R @ X_3n + t
        valid_n = torch.isfinite(P_3n).all(dim=0)
        if self._points_f4hw is None:
            self._points_f4hw = torch.zeros(self.frames, 4, h, w)
        slot = self._next
        self._points_f4hw[slot, :3] = torch.where(valid_n, P_3n, 0.0).view(3, h, w)
        self._points_f4hw[slot, 3] = valid_n.view(h, w).float()
        cam_T_world = np.linalg.inv(world_T_cam)
        if slot < len(self):
            self._cam_T_world_f44[slot], self._K_f33[slot] = cam_T_world, K.copy()
        else:
            self._cam_T_world_f44.append(cam_T_world)
            self._K_f33.append(K.copy())
        self._next = (slot + 1) % self.frames
