"""Training targets and losses (paper Sec. 3.2, 3.3).

Ground-truth masks: ``mask_i = 1`` where ``gt_depth <= d_i``, defined only
on valid pixels. Inverse depth is in 1/m.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "BALANCE_MIN_SHARE",
    "GRAD_SCALES",
    "gt_masks",
    "mask_bce",
    "inv_depth_l1",
    "log_gradient_l1",
    "downsample_nearest",
]

MASK_SCALE_WEIGHTS = (1.0, 0.5, 0.25, 0.125)
DISP_SCALE_WEIGHTS = (0.5, 0.1, 0.1, 0.1, 0.1, 0.1)


def gt_masks(depth_b1hw: torch.Tensor, planes_d: torch.Tensor) -> torch.Tensor:
    """(B, D, H, W) float masks ``depth <= d_i`` (invalid pixels give 0; mask them out).

    ``planes_d`` is (D,) for every sample or (B, D) per sample (m).
    """
    d = torch.nan_to_num(depth_b1hw, nan=float("inf"))
    planes = planes_d.reshape(-1, planes_d.shape[-1], 1, 1).to(d)
    return (d <= planes).to(depth_b1hw.dtype)


def downsample_nearest(x_bchw: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Nearest-neighbour resize (keeps NaN/invalid markers intact)."""
    if tuple(x_bchw.shape[-2:]) == tuple(size):
        return x_bchw
    return F.interpolate(x_bchw, size=size, mode="nearest")


BALANCE_MIN_SHARE = 0.1
"""``balanced`` BCE: a plane's share of positive pixels is clamped to [this, 1 - this] (weights <= 5)."""


def mask_bce(
    masks: list[torch.Tensor],
    depth_b1hw: torch.Tensor,
    valid_b1hw: torch.Tensor,
    planes_d: torch.Tensor,
    balanced: bool = False,
) -> torch.Tensor:
    """Pixel-wise binary cross-entropy of neighbour-averaged masks vs GT masks.

    The finest scale has weight 1 (the paper's loss); coarser scales, which
    the paper's decoder also predicts, get 0.5, 0.25, 0.125 so they learn
    something useful to pass on.

    With ``balanced`` each plane's positives (surface at or in front of it)
    and negatives count half each: in a batch where a share ``p`` of a
    plane's valid pixels is positive, they are weighted ``0.5 / p`` and
    ``0.5 / (1 - p)`` (``p`` clamped by :data:`BALANCE_MIN_SHARE`; the mean
    weight is 1 unless it is clamped). The plain BCE teaches each plane the prior of the
    training depths, nearly always 1 for far planes and 0 for near ones,
    which pulls ambiguous pixels towards the depths training saw most.
    """
    total = depth_b1hw.new_zeros(())
    for w, m in zip(MASK_SCALE_WEIGHTS, masks):
        size = (int(m.shape[-2]), int(m.shape[-1]))
        d = downsample_nearest(depth_b1hw, size)
        v = downsample_nearest(valid_b1hw.float(), size) > 0.5
        target = gt_masks(d, planes_d)
        bce = F.binary_cross_entropy(m.clamp(1e-6, 1 - 1e-6), target, reduction="none")
        vv = v.expand_as(bce).to(bce.dtype)
        count = vv.sum().clamp_min(1.0)
        if balanced:
            share_d = (target * vv).sum(dim=(0, 2, 3)) / vv.sum(dim=(0, 2, 3)).clamp_min(1.0)
            share = share_d.clamp(BALANCE_MIN_SHARE, 1.0 - BALANCE_MIN_SHARE).view(1, -1, 1, 1)
            vv = vv * torch.where(target > 0.5, 0.5 / share, 0.5 / (1.0 - share))
        total = total + w * (bce * vv).sum() / count
    return total


def inv_depth_l1(
    preds: list[torch.Tensor], depth_b1hw: torch.Tensor, valid_b1hw: torch.Tensor, relative: bool = False
) -> torch.Tensor:
    """Sum over scales of ``w_s * mean |inv_pred - inv_gt|`` over valid pixels (paper Eq. 4).

    With ``relative`` each pixel's error is divided by ``inv_gt``, i.e.
    weighted by its GT depth: ``|inv_pred - inv_gt| / inv_gt`` is, to first
    order, the L1-rel depth error the evaluation reports, which the plain
    inverse-depth L1 weights down by ``1 / depth`` at far pixels.
    """
    inv_gt = torch.where(
        valid_b1hw, 1.0 / torch.nan_to_num(depth_b1hw, nan=1.0).clamp_min(1e-3), torch.zeros_like(depth_b1hw)
    )
    total = depth_b1hw.new_zeros(())
    for w, p in zip(DISP_SCALE_WEIGHTS, preds):
        size = (int(p.shape[-2]), int(p.shape[-1]))
        g = downsample_nearest(inv_gt, size)
        v = (downsample_nearest(valid_b1hw.float(), size) > 0.5).to(p.dtype)
        err = (p - g).abs()
        if relative:
            err = err / torch.where(v > 0, g, torch.ones_like(g))
        total = total + w * (err * v).sum() / v.sum().clamp_min(1.0)
    return total


GRAD_SCALES = 4
""":func:`log_gradient_l1` compares gradients on this many pixel strides (1, 2, 4, 8)."""


def log_gradient_l1(
    inv_pred_b1hw: torch.Tensor, depth_b1hw: torch.Tensor, valid_b1hw: torch.Tensor, scales: int = GRAD_SCALES
) -> torch.Tensor:
    """Scale-invariant gradient matching of log depth (MegaDepth / MiDaS), averaged over pixel strides.

    ``R = log(inv_pred) - log(inv_gt)`` (the log of the depth ratio, unitless);
    the loss is the mean ``|dR/dx| + |dR/dy|`` over pairs of neighbouring valid
    pixels at strides 1, 2, 4 and 8. A depth map off by one factor everywhere
    scores 0: only the shape counts, so edges and slopes that the L1 blurs into
    the right mean are penalised. ``inv_pred`` is inverse depth (1/m) at
    any resolution; ``depth`` (m) and ``valid`` are resized to it (nearest).
    Returns a scalar (0 without valid pairs).
    """
    if scales < 1:
        raise ValueError(f"scales: need >= 1, got {scales}")
    size = (int(inv_pred_b1hw.shape[-2]), int(inv_pred_b1hw.shape[-1]))
    depth_b1hw = downsample_nearest(depth_b1hw, size)
    valid_b1hw = downsample_nearest(valid_b1hw.float(), size) > 0.5
    valid_b1hw = valid_b1hw & torch.isfinite(depth_b1hw) & (depth_b1hw > 0)
    log_gt_b1hw = torch.log(torch.where(valid_b1hw, depth_b1hw, torch.ones_like(depth_b1hw)))
    log_ratio_b1hw = torch.log(inv_pred_b1hw.float().clamp_min(1e-6)) + log_gt_b1hw  # log(pred depth / GT depth)
    total = log_ratio_b1hw.new_zeros(())
    for k in range(scales):
        stride = 2**k
        ratio_b1hw = log_ratio_b1hw[..., ::stride, ::stride]
        valid_f_b1hw = valid_b1hw[..., ::stride, ::stride].to(ratio_b1hw.dtype)
        for dim in (-1, -2):
            n = ratio_b1hw.shape[dim]
            if n < 2:
                continue
            both_valid = valid_f_b1hw.narrow(dim, 1, n - 1) * valid_f_b1hw.narrow(dim, 0, n - 1)
            step = (ratio_b1hw.narrow(dim, 1, n - 1) - ratio_b1hw.narrow(dim, 0, n - 1)).abs()
            total = total + (step * both_valid).sum() / both_valid.sum().clamp_min(1.0)
    return total / scales
