"""Classical plane sweep: windowed ZNCC or SAD cost, winner-take-all, parabola refinement.

The cost of plane ``i`` at a pixel is the mean over the neighbours that see
it of a windowed photometric cost between the reference and the neighbour
warped through plane ``i``:

- ``zncc``: ``1 - ZNCC`` of grey values over a ``window x window`` patch
  (invariant to gain and offset per patch), in [0, 2];
- ``sad``: mean absolute difference of the per-image normalised colours
  over the patch (the estimator normalises each image, so this is a
  gain-normalised SAD).

The winning plane gets sub-plane refinement by fitting a parabola through
its cost and its two neighbours' costs; the refined inverse depth is
interpolated between plane inverse depths. Confidence is the peak ratio
``1 - c_best / c_second`` with ``c_second`` the best cost outside the
winner's +-1 planes. Masks are the cumulative soft-min over planes.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from maskmvs_ros.core.estimator_config import PhotoCost
from maskmvs_ros.core.methods.base import MethodOutput

__all__ = ["PlaneSweepMethod"]


def _box(x: torch.Tensor, window: int) -> torch.Tensor:
    """Windowed mean over the last two dims of (M, C, H, W), edges renormalised."""
    return F.avg_pool2d(x, window, stride=1, padding=window // 2, count_include_pad=False)


def _sqrt(x: torch.Tensor) -> torch.Tensor:
    """Correctly rounded (IEEE) square root: the same bits in every run, with any thread count.

    On the CPU, torch's ``sqrt`` is MKL VML's ``vmsSqrt``: it is not always correctly rounded, and its first
    call in a process with 2 threads now and then takes another code path that gives other bits in about
    half the elements (1 of 25 fresh processes here; issue 15). numpy's float32 sqrt is the CPU's sqrt
    instruction. CUDA's sqrt is correctly rounded already.
    """
    if x.device.type != "cpu":
        return torch.sqrt(x)
    return torch.from_numpy(np.sqrt(x.float().contiguous().numpy())).to(x.dtype)


class PlaneSweepMethod:
    """Weights-free baseline using the same planes and neighbours as MaskMVS."""

    name = "planesweep"

    def __init__(self, cost: PhotoCost = PhotoCost.ZNCC, window: int = 7, temperature: float = 0.05) -> None:
        self.cost = PhotoCost(cost)
        self.window = int(window)
        self.temperature = float(temperature)

    def _cost_volume(self, ref_b3hw: torch.Tensor, warped_bnd3hw: torch.Tensor) -> torch.Tensor:
        """Per-neighbour cost (B, N, D, H, W)."""
        B, N, D, C, H, W = warped_bnd3hw.shape
        w = self.window
        src = warped_bnd3hw.reshape(B * N * D, C, H, W)
        ref = ref_b3hw.unsqueeze(1).expand(B, N * D, C, H, W).reshape(B * N * D, C, H, W)
        if self.cost is PhotoCost.SAD:
            return _box((src - ref).abs().mean(dim=1, keepdim=True), w).reshape(B, N, D, H, W)
        a = ref.mean(dim=1, keepdim=True)
        b = src.mean(dim=1, keepdim=True)
        mu_a, mu_b = _box(a, w), _box(b, w)
        var_a = (_box(a * a, w) - mu_a**2).clamp_min(0)
        var_b = (_box(b * b, w) - mu_b**2).clamp_min(0)
        cov = _box(a * b, w) - mu_a * mu_b
        zncc = cov / _sqrt(var_a * var_b + 1e-6)
        return (1.0 - zncc).reshape(B, N, D, H, W)

    def infer(
        self,
        ref_b3hw: torch.Tensor,
        warped_bnd3hw: torch.Tensor,
        valid_bndhw: torch.Tensor,
        planes_d: torch.Tensor,
    ) -> MethodOutput:
        """See :meth:`maskmvs_ros.core.methods.base.DepthMethod.infer`."""
        per_view = self._cost_volume(ref_b3hw, warped_bnd3hw)
        valid = valid_bndhw.to(per_view.dtype)
        n_valid = valid.sum(dim=1)
        # Uncovered pixels get a cost above every real one (a tensor, so no host sync).
        worst = (
            torch.full_like(n_valid, 2.0) if self.cost is PhotoCost.ZNCC else (per_view.amax() + 1.0).expand_as(n_valid)
        )
        cost = torch.where(n_valid > 0, (per_view * valid).sum(dim=1) / n_valid.clamp_min(1), worst)
        B, D, H, W = cost.shape
        best = cost.argmin(dim=1, keepdim=True)  # B 1 H W
        lo = (best - 1).clamp(0, D - 1)
        hi = (best + 1).clamp(0, D - 1)
        c0 = cost.gather(1, best)
        cl = cost.gather(1, lo)
        ch = cost.gather(1, hi)
        denom = cl - 2 * c0 + ch
        offset = torch.where(denom > 1e-9, 0.5 * (cl - ch) / denom.clamp_min(1e-9), torch.zeros_like(denom))
        interior = (best > 0) & (best < D - 1)
        offset = torch.where(interior, offset.clamp(-0.5, 0.5), torch.zeros_like(offset))
        inv_planes = (1.0 / planes_d).to(cost)
        idx = best.to(cost) + offset
        i0 = idx.floor().clamp(0, D - 1).long()
        i1 = (i0 + 1).clamp(max=D - 1)
        frac = idx - i0.to(cost)
        inv = inv_planes[i0] * (1 - frac) + inv_planes[i1] * frac
        # Peak ratio confidence against the best cost outside the winner's +-1 neighbourhood.
        planes_idx = torch.arange(D, device=cost.device).view(1, D, 1, 1)
        near = (planes_idx - best).abs() <= 1
        second = torch.where(near, torch.full_like(cost, float("inf")), cost).amin(dim=1, keepdim=True)
        second = torch.where(torch.isfinite(second), second, c0 + 1.0)
        conf = (1.0 - c0 / second.clamp_min(1e-6)).clamp(0.0, 1.0)
        conf = torch.where(n_valid.amax(dim=1, keepdim=True) > 0, conf, torch.zeros_like(conf))
        prob = torch.softmax(-cost / self.temperature, dim=1)
        masks = prob.cumsum(dim=1).clamp(0.0, 1.0)
        return MethodOutput(inv_depth_b1hw=inv, masks_bdhw=masks, confidence_b1hw=conf)
