"""The interface every depth method implements."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch

__all__ = ["MethodOutput", "DepthMethod"]


@dataclass
class MethodOutput:
    """What a method returns at network resolution.

    Attributes:
        inv_depth_b1hw: inverse depth (1/m), >= 0.
        masks_bdhw: P(depth <= d_i) per plane, in [0, 1].
        confidence_b1hw: per-pixel confidence in [0, 1].
    """

    inv_depth_b1hw: torch.Tensor
    masks_bdhw: torch.Tensor
    confidence_b1hw: torch.Tensor


class DepthMethod(Protocol):
    """A depth method: consumes the plane-swept volume built by the estimator."""

    name: str

    def infer(
        self,
        ref_b3hw: torch.Tensor,
        warped_bnd3hw: torch.Tensor,
        valid_bndhw: torch.Tensor,
        planes_d: torch.Tensor,
    ) -> MethodOutput:
        """Depth from the normalised reference and its warped neighbours.

        Args:
            ref_b3hw: normalised reference image.
            warped_bnd3hw: normalised neighbours warped through each plane
                (zero, the mean, where out of view).
            valid_bndhw: True where a warp lands inside its source image.
            planes_d: plane depths (m), nearest first.
        """
        ...
