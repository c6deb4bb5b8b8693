"""Planar homographies and one-call batched warping onto fronto-parallel planes.

For a fronto-parallel plane ``z = d`` (metres) in the reference camera, a
reference pixel ``p`` maps to the neighbour (source) pixel

    H_i p,   H_i = K (R + t (0, 0, 1/d_i)) K^-1          (paper, Sec. 3.2)

with ``(R, t)`` = ``src_T_ref``. When the source view has its own intrinsics
the left ``K`` is the source's (``K_src (R + t n^T / d_i) K_ref^-1``).
Pixel coordinates are in pixels with the
centre of the top-left pixel at (0, 0).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["plane_homographies", "warp_to_planes"]


def plane_homographies(
    K_b33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    depths_d: torch.Tensor,
    K_src_bn33: torch.Tensor | None = None,
) -> torch.Tensor:
    """Homographies from reference pixels to source pixels for every plane.

    Args:
        K_b33: (B, 3, 3) reference intrinsics (px).
        src_T_ref_bn44: (B, N, 4, 4) reference-to-source poses (m).
        depths_d: (D,) plane depths in metres (reference camera z).
        K_src_bn33: optional (B, N, 3, 3) source intrinsics; default ``K_b33``.

    Returns:
        (B, N, D, 3, 3) homographies.
    """
    R = src_T_ref_bn44[..., :3, :3]  # B N 3 3
    t = src_T_ref_bn44[..., :3, 3:4]  # B N 3 1
    n = torch.zeros(3, dtype=K_b33.dtype, device=K_b33.device)
    n[2] = 1.0
    inv_d = (1.0 / depths_d).to(K_b33)  # D
    tn = t @ n.view(1, 3)  # B N 3 3
    M = R.unsqueeze(2) + tn.unsqueeze(2) * inv_d.view(1, 1, -1, 1, 1)  # B N D 3 3
    K_src = K_b33[:, None, None] if K_src_bn33 is None else K_src_bn33.to(K_b33)[:, :, None]
    K_inv = torch.linalg.inv(K_b33)[:, None, None]
    return K_src @ M @ K_inv


def warp_to_planes(
    src_bn3hw: torch.Tensor,
    K_b33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    depths_d: torch.Tensor,
    K_src_bn33: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Warp every source image through every plane into the reference view.

    One batched ``grid_sample`` call does all (B, N, D) warps.

    Args:
        src_bn3hw: (B, N, C, H, W) source (neighbour) images.
        K_b33: (B, 3, 3) intrinsics (px) for this image size.
        src_T_ref_bn44: (B, N, 4, 4) reference-to-source poses (m).
        depths_d: (D,) plane depths (m).
        K_src_bn33: optional (B, N, 3, 3) source intrinsics (px); default ``K_b33``.

    Returns:
        warped_bndchw: (B, N, D, C, H, W), zero where the source is out of view.
        valid_bndhw: (B, N, D, H, W) bool, True where the warp lands inside the
            source image and in front of its camera.
    """
    if src_bn3hw.dim() != 5:
        raise ValueError(f"src_bn3hw: expected (B, N, C, H, W), got {tuple(src_bn3hw.shape)}")
    B, N, C, H, W = src_bn3hw.shape
    D = depths_d.numel()
    Hm = plane_homographies(
        K_b33.to(torch.float64),
        src_T_ref_bn44.to(torch.float64),
        depths_d.to(torch.float64),
        None if K_src_bn33 is None else K_src_bn33.to(torch.float64),
    )
    ys, xs = torch.meshgrid(
        torch.arange(H, dtype=torch.float64, device=src_bn3hw.device),
        torch.arange(W, dtype=torch.float64, device=src_bn3hw.device),
        indexing="ij",
    )
    pix_3p = torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(H * W, dtype=torch.float64, device=xs.device)])
    proj = Hm @ pix_3p  # B N D 3 P
    z = proj[..., 2, :]
    z_safe = torch.where(z.abs() < 1e-9, torch.full_like(z, 1e-9), z)
    u = proj[..., 0, :] / z_safe
    v = proj[..., 1, :] / z_safe
    valid = (z > 1e-9) & (u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5)
    # align_corners=False: normalised coordinate -1 is the left edge of pixel 0.
    gx = (u + 0.5) / W * 2.0 - 1.0
    gy = (v + 0.5) / H * 2.0 - 1.0
    gx = torch.where(valid, gx, torch.full_like(gx, -2.0))
    gy = torch.where(valid, gy, torch.full_like(gy, -2.0))
    grid = torch.stack([gx, gy], dim=-1).to(src_bn3hw.dtype)  # B N D P 2
    grid = grid.reshape(B * N, D * H, W, 2)
    # "border" so that valid samples in the outer half pixel are not blended with
    # zeros; everything outside the source is zeroed by ``valid`` below.
    warped = F.grid_sample(
        src_bn3hw.reshape(B * N, C, H, W), grid, mode="bilinear", padding_mode="border", align_corners=False
    )  # BN C DH W
    warped = warped.reshape(B, N, C, D, H, W).permute(0, 1, 3, 2, 4, 5)
    valid = valid.reshape(B, N, D, H, W)
    warped = warped * valid.unsqueeze(3).to(warped.dtype)
    return warped, valid
