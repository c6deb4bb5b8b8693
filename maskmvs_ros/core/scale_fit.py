"""Per-frame scale from parallax: the one factor on a depth map that best explains the neighbours' pixels.

A network that has learnt what rooms usually look like can read a scene's
shape well and its scale wrongly (the demo's rooms: sc-inv 0.08 at a scale
of 1.22). The poses fix the scale: with the depth of every pixel multiplied
by ``s``, each neighbour's pixel lands at ``A p + b rho(p) / s`` (the plane
sweep's map, :func:`~maskmvs_ros.core.geometry.warp.plane_sweep_affine`,
with the pixel's own inverse depth ``rho`` in m^-1). For a grid of scales
this samples the neighbours and scores the photometric error against the
reference (normalised images, truncated L1, on the more textured half of the
pixels that every scale sees inside every neighbour). The scale of the least
error, refined by a parabola in log scale, is the frame's; at the grid's
ends, or where the error curve is flat, the frame keeps scale 1.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from maskmvs_ros.core.geometry.warp import _grid_constants, plane_sweep_affine

__all__ = ["ScaleFit", "photometric_scale"]


class ScaleFit:
    """The search of :func:`photometric_scale`: log-uniform scales ``1 / range .. range``, steps of about 3.7%.

    Args:
        scale_range: the largest factor searched either way (> 1), e.g. 1.6 for 0.625-1.6.
        log_step: the grid's step in log scale (0.036: 3.7%); the grid always holds 1.
        truncate: the photometric error's truncation, in normalised image units (std of the image).
        min_gain: the least relative drop of the error from scale 1 that counts as a fit.
        max_pixels: the most pixels scored (evenly spread over the more textured half).
    """

    def __init__(
        self,
        scale_range: float = 1.6,
        log_step: float = 0.036,
        truncate: float = 1.0,
        min_gain: float = 0.02,
        max_pixels: int = 2048,
    ) -> None:
        if not (scale_range > 1.0 and math.isfinite(scale_range)):
            raise ValueError(f"scale_range: must be a finite factor above 1, got {scale_range}")
        half = max(1, math.ceil(math.log(scale_range) / log_step))
        self.scale_range, self.steps, self.truncate, self.min_gain = scale_range, 2 * half + 1, truncate, min_gain
        self.max_pixels = max_pixels
        self.log_scales_s = torch.arange(-half, half + 1, dtype=torch.float64) * (math.log(scale_range) / half)


def _textured_pixels(gray_hw: torch.Tensor, max_pixels: int) -> torch.Tensor:
    """Flat indices (at most ``max_pixels``, evenly spread) of the pixels whose gradient is above the median."""
    gx = F.pad(gray_hw[:, 1:] - gray_hw[:, :-1], (0, 1, 0, 0)).abs()
    gy = F.pad(gray_hw[1:, :] - gray_hw[:-1, :], (0, 0, 0, 1)).abs()
    mag = (gx + gy).flatten()
    idx = torch.nonzero(mag > mag.median()).flatten()
    stride = max(1, -(-idx.numel() // max_pixels))
    return idx[::stride]


def _errors(
    ap_n3p: torch.Tensor,
    b_n3: torch.Tensor,
    rho_sp: torch.Tensor,
    src_n1hw: torch.Tensor,
    ref_p: torch.Tensor,
    truncate: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Truncated |error| (N, S, P) at ``A p + b rho`` in each neighbour, and (N, 1, P): inside at every scale.

    A pixel's samples over the scales lie on one image segment (``A p + b rho`` is linear in ``rho``), so it
    is inside the image and in front of the camera at every scale when it is at the first and the last.
    """
    H, W = src_n1hw.shape[-2:]
    ends = [0, rho_sp.shape[0] - 1]

    def row(r: int) -> torch.Tensor:  # (N, S, P): row r of A p + b rho
        return torch.addcmul(ap_n3p[:, r, None, :], b_n3[:, r, None, None], rho_sp.unsqueeze(0))

    z = row(2)
    inside = (z[:, ends] > 1e-6).all(dim=1, keepdim=True)
    inv_z = z.clamp_min_(1e-6).reciprocal_()
    grid = torch.empty(*z.shape, 2, device=z.device)
    for r, size in ((0, W), (1, H)):
        g = torch.mul(row(r), inv_z, out=grid[..., r])
        inside &= (g[:, ends].abs() <= 1.0 - 1.0 / size).all(dim=1, keepdim=True)  # NaN: outside
    grid.clamp_(-2.0, 2.0)
    sampled = F.grid_sample(src_n1hw, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return sampled[:, 0].sub_(ref_p).abs_().clamp_max_(truncate), inside


def photometric_scale(
    ref_b3hw: torch.Tensor,
    src_bn3hw: torch.Tensor,
    K_b33: torch.Tensor,
    K_src_bn33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    inv_depth_b1hw: torch.Tensor,
    fit: ScaleFit,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The factor (B,) on depth that best explains the neighbours, and the error curve (B, steps).

    ``ref_b3hw`` and ``src_bn3hw`` are normalised images at the depth map's
    size (H x W), ``K_*`` in px at that size, ``src_T_ref_bn44`` in m (the
    reference camera frame to each neighbour's), ``inv_depth_b1hw`` in m^-1.
    The error is that of the channel means (grey), on at most
    :attr:`ScaleFit.max_pixels` of the more textured half of the pixels.
    A frame without a clear minimum inside the grid gets 1.
    """
    B, N, C, H, W = src_bn3hw.shape
    S = fit.steps
    dev = ref_b3hw.device
    A, b = plane_sweep_affine(K_b33.double(), src_T_ref_bn44.double(), K_src_bn33.double())  # (B, N, 3, 3), (B, N, 3)
    pix_2p, to_grid, _ = _grid_constants(H, W, dev)  # the warp's pixel centres and pixel -> grid_sample map
    A = (to_grid @ A).float()
    b = (to_grid @ b.unsqueeze(-1)).squeeze(-1).float()
    inv_s = torch.exp(-fit.log_scales_s).float().to(dev)  # 1 / s
    ref_gray = ref_b3hw.float().mean(dim=1)  # (B, H, W)
    src_gray = src_bn3hw.float().mean(dim=2, keepdim=True)  # (B, N, 1, H, W)
    scale = torch.ones(B, dtype=torch.float32, device=dev)
    curves = torch.zeros(B, S, dtype=torch.float32, device=dev)
    for i in range(B):
        idx = _textured_pixels(ref_gray[i], fit.max_pixels)
        pix_3p = torch.cat([pix_2p[:, idx], torch.ones(1, idx.numel(), device=dev)])
        rho_sp = inv_depth_b1hw[i].reshape(-1)[idx].float().unsqueeze(0) * inv_s.unsqueeze(1)  # (S, P)
        err, use = _errors(A[i] @ pix_3p, b[i], rho_sp, src_gray[i], ref_gray[i].reshape(-1)[idx], fit.truncate)
        counts = use.sum(dim=2).clamp_min(1)  # (N, 1)
        c = (err.masked_fill_(~use, 0.0).sum(dim=2) / counts).mean(dim=0).double()  # (S,)
        curves[i] = c.float()
        k = int(torch.argmin(c))
        mid = c[S // 2]
        if not (0 < k < S - 1) or int(use.sum()) < 64 or not bool(mid > 0) or float((mid - c[k]) / mid) < fit.min_gain:
            continue
        lo, m0, hi = float(c[k - 1]), float(c[k]), float(c[k + 1])
        denom = lo - 2 * m0 + hi
        offset = 0.5 * (lo - hi) / denom if denom > 0 else 0.0
        step = float(fit.log_scales_s[1] - fit.log_scales_s[0])
        scale[i] = math.exp(float(fit.log_scales_s[k]) + max(-0.5, min(0.5, offset)) * step)
    return scale, curves
