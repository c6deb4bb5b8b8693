"""Plane-relative output: DispNet's inverse depth is read in units of its reference planes.

A weights file's planes (``ModelConfig.planes_m``) are its *reference*
planes. DispNet predicts an inverse depth ``h`` in their units: ``h`` equal
to the reference inverse depth of plane i means "on plane i". The metric
inverse depth for the planes a frame was actually swept with is the
piecewise-linear map that sends each reference plane's inverse depth to the
frame's plane i (linear extrapolation beyond the first and last plane):

    inv = a_k + (h - r_k) (a_{k+1} - a_k) / (r_{k+1} - r_k),   r_k <= h < r_{k+1}

``r`` and ``a`` are the reference and the frame's inverse depths (1/m).
With the reference planes the map is the identity, so weights trained
before this map existed give the same depth; with planes uniform in inverse
depth it is affine ("soft plane index"). MaskNet is plane-relative by
construction (it sees each plane's warp), so the pair works for any plane
range a user sets: 0.2-1.5 m for a bin, 0.5-10 m for a room.
"""

from __future__ import annotations

import torch

__all__ = ["reference_to_inverse_depth"]


def reference_to_inverse_depth(h_b1hw: torch.Tensor, ref_inv_d: torch.Tensor, inv_bd: torch.Tensor) -> torch.Tensor:
    """Map network inverse depth in reference-plane units to metric inverse depth (1/m).

    Args:
        h_b1hw: (B, 1, H, W) network output, reference units (1/m of the reference planes).
        ref_inv_d: (D,) inverse depths (1/m) of the reference planes, nearest plane first.
        inv_bd: (B, D) or (D,) inverse depths (1/m) of the planes each sample was swept with,
            nearest first.

    Returns:
        (B, 1, H, W) float32 inverse depth (1/m); differentiable in ``h_b1hw``.
    """
    B, D = h_b1hw.shape[0], ref_inv_d.numel()
    if inv_bd.shape[-1] != D:
        raise ValueError(f"inv_bd: expected {D} planes like ref_inv_d, got shape {tuple(inv_bd.shape)}")
    h = h_b1hw.float()
    r = ref_inv_d.to(h).flip(0)  # ascending inverse depth: farthest plane first
    a = inv_bd.to(h).reshape(-1, D).flip(-1).expand(B, D)
    idx = torch.searchsorted(r, h.detach().reshape(-1).contiguous()).clamp(1, D - 1)
    lo = (idx - 1).reshape(B, -1)
    hi = idx.reshape(B, -1)
    r_lo, r_hi = r[lo], r[hi]
    a_lo, a_hi = a.gather(1, lo), a.gather(1, hi)
    t = (h.reshape(B, -1) - r_lo) / (r_hi - r_lo)
    return (a_lo + t * (a_hi - a_lo)).reshape(h.shape)
