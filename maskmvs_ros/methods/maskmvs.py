"""The MaskMVS method: MaskNet masks averaged over neighbours, then DispNet."""

from __future__ import annotations

import torch

from maskmvs_ros.methods.base import MethodOutput
from maskmvs_ros.model import MaskMVSModel
from maskmvs_ros.plane_units import reference_to_inverse_depth

__all__ = ["MaskMVSMethod", "mask_confidence"]


def mask_confidence(masks_bdhw: torch.Tensor, valid_bndhw: torch.Tensor) -> torch.Tensor:
    """Confidence (B, 1, H, W) in [0, 1] from mask decisiveness and view coverage.

    Decisiveness is ``1 - mean_i 4 m_i (1 - m_i)``: 1 when every mask is a
    clear 0 or 1, 0 when all are 0.5. Coverage is the share of (neighbour,
    plane) warps that land inside a neighbour image.
    """
    decisive = 1.0 - (4.0 * masks_bdhw * (1.0 - masks_bdhw)).mean(dim=1, keepdim=True)
    coverage = valid_bndhw.to(masks_bdhw.dtype).mean(dim=(1, 2)).unsqueeze(1)
    return (decisive * coverage).clamp(0.0, 1.0)


class MaskMVSMethod:
    """Runs a :class:`MaskMVSModel` in eval mode on the estimator's volume.

    DispNet's output is read in units of the weights' reference planes and
    mapped to the planes of the sweep (:mod:`maskmvs_ros.plane_units`), so any
    plane set with the weights' plane count works.
    """

    name = "maskmvs"

    def __init__(self, model: MaskMVSModel) -> None:
        self.model = model.eval()
        planes = torch.as_tensor(model.config.planes_m, dtype=torch.float32)
        self.ref_inv_d = (1.0 / planes).to(next(model.parameters()).device)

    def infer(
        self,
        ref_b3hw: torch.Tensor,
        warped_bnd3hw: torch.Tensor,
        valid_bndhw: torch.Tensor,
        planes_d: torch.Tensor,
    ) -> MethodOutput:
        """See :meth:`maskmvs_ros.methods.base.DepthMethod.infer`."""
        masks, h = self.model(ref_b3hw, warped_bnd3hw)
        inv = reference_to_inverse_depth(h, self.ref_inv_d.to(h.device), 1.0 / planes_d.float())
        return MethodOutput(inv_depth_b1hw=inv, masks_bdhw=masks, confidence_b1hw=mask_confidence(masks, valid_bndhw))
