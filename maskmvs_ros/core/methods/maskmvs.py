"""The MaskMVS method: MaskNet masks averaged over neighbours, then DispNet."""

from __future__ import annotations

import copy
from typing import cast

import torch
import torch.nn as nn

from maskmvs_ros.core.geometry.warp import rgbw_buffer
from maskmvs_ros.core.methods.base import MethodOutput
from maskmvs_ros.core.model import MaskMVSModel
from maskmvs_ros.core.networks.blocks import fold_batchnorm, fuse_activations
from maskmvs_ros.core.networks.masknet import MASKNET_COSTS, MaskNet, masknet_in_channels
from maskmvs_ros.core.plane_units import reference_to_inverse_depth
from maskmvs_ros.core.precision import Precision, cpu_bf16_convolutions

__all__ = [
    "MaskMVSMethod",
    "mask_confidence",
    "inside_count",
    "view_coverage",
    "inference_model",
    "masknet_input",
    "interleave_first_conv",
    "dispnet_input",
]


def inside_count(valid_bndhw: torch.Tensor) -> torch.Tensor:
    """(B, H, W) int32: how many of the (neighbour, plane) warps land inside a neighbour image."""
    return valid_bndhw.sum(dim=(1, 2), dtype=torch.int32)


def view_coverage(inside_bhw: torch.Tensor, warps: int) -> torch.Tensor:
    """(B, 1, H, W) float32: the share of ``warps`` (neighbour, plane) warps inside, from :func:`inside_count`.

    Counts of several neighbour sets can be summed first (thread mode ``neighbours``).
    """
    return inside_bhw.unsqueeze(1).float().div_(warps)


def mask_confidence(masks_bdhw: torch.Tensor, coverage_b1hw: torch.Tensor) -> torch.Tensor:
    """Confidence (B, 1, H, W) in [0, 1] from mask decisiveness and view coverage (:func:`view_coverage`).

    Decisiveness is ``1 - mean_i 4 m_i (1 - m_i)``: 1 when every mask is a
    clear 0 or 1, 0 when all are 0.5.
    """
    m = masks_bdhw
    spread = (m - m * m).mean(dim=1, keepdim=True)  # mean_i m_i (1 - m_i)
    return spread.mul_(-4.0).add_(1.0).mul_(coverage_b1hw).clamp_(0.0, 1.0)


def inference_model(model: MaskMVSModel, precision: Precision, device: torch.device) -> MaskMVSModel:
    """An eval-mode copy of ``model`` on ``device`` for ``precision`` (fp32, bf16 or fp16).

    BatchNorm is folded into the convolutions. For bf16 / fp16 the weights
    are cast once (autocast would cast them on every call) and the model and
    its padded inputs use channels_last, the layout oneDNN's bf16 and cuDNN's
    fp16 convolutions are fast in; on a CPU each MaskNet convolution and its
    ReLU then run as one oneDNN call (:func:`fuse_activations`, same values)
    where oneDNN has bf16 convolutions (:func:`cpu_bf16_convolutions`; elsewhere
    bf16 runs unfused and emulated, slowly).
    """
    m = fold_batchnorm(copy.deepcopy(model).eval()).to(device)
    for p in m.parameters():
        p.requires_grad_(False)
    if precision is not Precision.FP32:
        m = m.to(dtype=precision.dtype, memory_format=torch.channels_last)  # type: ignore[call-overload]
        m.masknet.memory_format = m.dispnet.memory_format = torch.channels_last
        if device.type == "cpu" and cpu_bf16_convolutions():
            fuse_activations(m.masknet)  # DispNet's LeakyReLU convolutions measured slower fused
    return cast(MaskMVSModel, m)


def _padded_nhwc(
    B: int, H: int, W: int, C: int, multiple: int, dtype: torch.dtype, device: torch.device
) -> torch.Tensor:
    """An empty (B, Hp, Wp, C) buffer, Hp and Wp the multiples of ``multiple`` at or above H and W."""
    Hp, Wp = -(-H // multiple) * multiple, -(-W // multiple) * multiple
    return torch.empty(B, Hp, Wp, C, dtype=dtype, device=device)


def _replicate_edges(x_bhwc: torch.Tensor, H: int, W: int) -> None:
    """Fill the padding of an NHWC buffer from its last row, then its last column (``F.pad`` replicate)."""
    x_bhwc[:, H:, :W] = x_bhwc[:, H - 1 : H, :W]
    x_bhwc[:, :, W:] = x_bhwc[:, :, W - 1 : W]


def dispnet_input(ref_b3hw: torch.Tensor, masks_bdhw: torch.Tensor, multiple: int, dtype: torch.dtype) -> torch.Tensor:
    """DispNet's padded input (B, 3 + D, Hp, Wp), channels_last, in ``dtype``: its cat + replicate pad in one pass."""
    B, D, H, W = masks_bdhw.shape
    x = _padded_nhwc(B, H, W, 3 + D, multiple, dtype, ref_b3hw.device)
    x[:, :H, :W, :3] = ref_b3hw.permute(0, 2, 3, 1)
    x[:, :H, :W, 3:] = masks_bdhw.permute(0, 2, 3, 1)
    _replicate_edges(x, H, W)
    return x.permute(0, 3, 1, 2)


def masknet_input(
    ref_b3hw: torch.Tensor, warped_bnd3hw: torch.Tensor, multiple: int, dtype: torch.dtype, cost: str = "none"
) -> torch.Tensor:
    """MaskNet's padded input (B*N, 4 D (+ 4), Hp, Wp), channels_last, in ``dtype``, plane-interleaved, in one pass.

    Every plane takes four channels: its warp's RGB, then one more. The
    fourth channels of planes 0, 1 and 2 carry the reference's RGB; the rest
    hold values the first convolution multiplies by zero
    (:func:`interleave_first_conv`). With ``cost="absdiff"`` the fourth
    channels of planes 3 and up carry those planes' costs
    (:func:`~maskmvs_ros.core.networks.masknet.absdiff_cost`), and four more
    channels at the end those of planes 0, 1 and 2, then a zero. Padding
    replicates the edges to ``multiple`` px, as MaskNet's own concatenation
    does. For a 16-bit ``dtype`` and a warp from OpenCV (:func:`rgbw_buffer`),
    a plane's four channels are one 64-bit word, so the layout change is a
    plain transpose (and a warp made in ``dtype``,
    :attr:`MaskMVSMethod.warp_dtype`, is not cast again).
    """
    B, N, D, C, H, W = warped_bnd3hw.shape
    if cost not in MASKNET_COSTS:
        raise ValueError(f"cost: expected one of {', '.join(MASKNET_COSTS)}, got {cost!r}")
    groups = D + (1 if cost == "absdiff" else 0)
    flat = _padded_nhwc(B * N, H, W, 4 * groups, multiple, dtype, ref_b3hw.device)
    Hp, Wp = flat.shape[1:3]
    x = flat.view(B, N, Hp, Wp, groups, 4)
    rgbw = rgbw_buffer(warped_bnd3hw)
    if rgbw is not None and dtype.itemsize == 2:
        words_bndhw = rgbw.to(dtype).view(torch.int64).view(B, N, D, H, W)  # no copy for a warp in ``dtype``
        flat.view(torch.int64).view(B, N, Hp, Wp, groups)[:, :, :H, :W, :D] = words_bndhw.permute(0, 1, 3, 4, 2)
    else:
        x[:, :, :H, :W, :D, :3] = warped_bnd3hw.to(dtype).permute(0, 1, 4, 5, 2, 3)
        if cost == "none":
            x[:, :, :H, :W, 3:D, 3] = 0.0
    ref_bhw3 = ref_b3hw.permute(0, 2, 3, 1)
    x[:, :, :H, :W, :3, 3] = ref_bhw3.unsqueeze(1)
    if cost == "absdiff":
        # From the values the network sees (``dtype``), in float32, rounded once (MaskNet's own forward on
        # 16-bit inputs rounds the difference too: the two can differ in the last bit).
        rgb = x[:, :, :H, :W, :D, :3].float()
        cost_bnhwd = (rgb - ref_bhw3.to(dtype).float()[:, None, :, :, None, :]).abs().mean(dim=-1)
        x[:, :, :H, :W, 3:D, 3] = cost_bnhwd[..., 3:]
        x[:, :, :H, :W, D, :3] = cost_bnhwd[..., :3]
        x[:, :, :H, :W, D, 3] = 0.0
    _replicate_edges(flat, H, W)
    return flat.permute(0, 3, 1, 2)


def interleave_first_conv(masknet: MaskNet, num_planes: int) -> None:
    """Reorder MaskNet's first convolution, in place, for :func:`masknet_input`'s plane-interleaved channels.

    Its input channels go from (reference RGB, plane 0 RGB, plane 1 RGB, ...
    [, the planes' costs]) to four per plane (plane d RGB at 4 d .. 4 d + 2,
    reference channel c at 4 c + 3; with ``cost="absdiff"`` plane d's cost at
    4 d + 3 for d >= 3 and at 4 D + d for d < 3; zero weights on the other
    channels): the same sums of products, for ``masknet.cost``. Needs at least 3 planes.
    """
    conv = next(m for m in masknet.modules() if isinstance(m, nn.Conv2d))
    w = conv.weight.detach()
    D, cost, (c_out, c_in, kh, kw) = num_planes, masknet.cost, w.shape
    if c_in != masknet.in_channels or c_in != masknet_in_channels(D, cost):
        raise ValueError(f"interleave_first_conv: {c_in} input channels do not fit D={D} planes with cost {cost!r}")
    groups = D + (1 if cost == "absdiff" else 0)
    inter = w.new_zeros(c_out, groups, 4, kh, kw)
    inter[:, :D, :3] = w[:, 3 : 3 + 3 * D].reshape(c_out, D, 3, kh, kw)
    inter[:, :3, 3] = w[:, :3]
    if cost == "absdiff":
        cost_w = w[:, 3 + 3 * D :]
        inter[:, 3:D, 3] = cost_w[:, 3:]
        inter[:, D, :3] = cost_w[:, :3]
    conv.weight = nn.Parameter(
        inter.reshape(c_out, 4 * groups, kh, kw).contiguous(memory_format=torch.channels_last), requires_grad=False
    )
    conv.in_channels = masknet.in_channels = 4 * groups


class MaskMVSMethod:
    """Runs a :class:`MaskMVSModel` for inference at a resolved ``precision`` on ``device``.

    ``compile`` wraps both networks in ``torch.compile`` for a fixed input
    size; on CUDA with ``mode="reduce-overhead"``, which replays CUDA graphs.

    DispNet's output is read in units of the weights' reference planes and
    mapped to the planes of the sweep (:mod:`maskmvs_ros.core.plane_units`), so any
    plane set with the weights' plane count works.
    """

    name = "maskmvs"

    def __init__(
        self,
        model: MaskMVSModel,
        precision: Precision = Precision.FP32,
        device: torch.device | None = None,
        compile: bool = False,
    ) -> None:
        if precision is Precision.AUTO:
            raise ValueError(
                "MaskMVSMethod: resolve Precision.AUTO first (maskmvs_ros.core.precision.resolve_precision)"
            )
        self.precision = precision
        self.device = device or next(model.parameters()).device
        self.source_model = model
        """The model as given (training layout), kept for FLOP counts and the bench baseline."""
        self.model = inference_model(model, precision, self.device)
        self.ref_inv_d = 1.0 / torch.as_tensor(model.config.planes_m, dtype=torch.float32, device=self.device)
        self.pad = self.model.masknet.pad_multiple
        # channels_last inference builds MaskNet's input in one pass (a compiled MaskNet keeps its own forward).
        D = model.config.num_planes
        self._one_pass_input = self.model.masknet.memory_format is torch.channels_last and not compile and D >= 3
        if self._one_pass_input:
            interleave_first_conv(self.model.masknet, D)
        if compile:
            mode = "reduce-overhead" if self.device.type == "cuda" else None
            self.model.masknet = torch.compile(self.model.masknet, mode=mode, dynamic=False)  # type: ignore[assignment]
            self.model.dispnet = torch.compile(self.model.dispnet, mode=mode, dynamic=False)  # type: ignore[assignment]

    @property
    def warp_dtype(self) -> torch.dtype:
        """The dtype the warp should deliver: the networks' own with the one-pass input, else float32."""
        return self.precision.dtype if self._one_pass_input else torch.float32

    def _autocast(self) -> torch.autocast:
        return torch.autocast(
            self.device.type, dtype=self.precision.dtype, enabled=self.precision is not Precision.FP32
        )

    def masks(self, ref_b3hw: torch.Tensor, warped_bnd3hw: torch.Tensor) -> torch.Tensor:
        """Neighbour-averaged MaskNet masks (B, D, H, W) in the method's precision."""
        dtype = self.precision.dtype
        with self._autocast():
            if self._one_pass_input:
                B, N, D, _, H, W = warped_bnd3hw.shape
                x = masknet_input(ref_b3hw, warped_bnd3hw, self.pad, dtype, self.model.masknet.cost)
                out = self.model.masknet.forward_padded(x, H, W)
                out_bndhw = cast(torch.Tensor, out).reshape(B, N, D, H, W)
                return out_bndhw[:, 0] if N == 1 else out_bndhw.mean(dim=1)
            return cast(torch.Tensor, self.model.masks(ref_b3hw.to(dtype), warped_bnd3hw.to(dtype)))  # eval: one scale

    def inverse_depth(self, ref_b3hw: torch.Tensor, masks_bdhw: torch.Tensor) -> torch.Tensor:
        """DispNet output (B, 1, H, W): inverse depth in the reference planes' units, in the method's precision."""
        dtype = self.precision.dtype
        with self._autocast():
            if self._one_pass_input:
                B, D, H, W = masks_bdhw.shape
                x0 = dispnet_input(ref_b3hw, masks_bdhw, self.model.dispnet.pad_multiple, dtype)
                return cast(torch.Tensor, self.model.dispnet.forward_padded(x0, H, W))
            return self.model.dispnet(ref_b3hw.to(dtype), masks_bdhw)

    def infer(
        self,
        ref_b3hw: torch.Tensor,
        warped_bnd3hw: torch.Tensor,
        valid_bndhw: torch.Tensor,
        planes_d: torch.Tensor,
    ) -> MethodOutput:
        """See :meth:`maskmvs_ros.core.methods.base.DepthMethod.infer`; outputs are float32."""
        N, D = valid_bndhw.shape[1:3]
        coverage = view_coverage(inside_count(valid_bndhw), N * D)
        return self.infer_from_masks(ref_b3hw, self.masks(ref_b3hw, warped_bnd3hw), coverage, planes_d)

    def infer_from_masks(
        self,
        ref_b3hw: torch.Tensor,
        masks: torch.Tensor,
        coverage_b1hw: torch.Tensor,
        planes_d: torch.Tensor,
    ) -> MethodOutput:
        """DispNet and confidence from neighbour-averaged masks (B, D, H, W) and the views' coverage (float32 out)."""
        h = self.inverse_depth(ref_b3hw, masks)
        inv = reference_to_inverse_depth(h, self.ref_inv_d, 1.0 / planes_d.float())
        masks = masks.float()
        return MethodOutput(inv_depth_b1hw=inv, masks_bdhw=masks, confidence_b1hw=mask_confidence(masks, coverage_b1hw))
