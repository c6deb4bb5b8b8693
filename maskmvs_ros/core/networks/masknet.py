"""MaskNet: reference + plane-swept neighbour volume -> D masks (paper Sec. 3.2).

Mask ``i`` is P(the surface on the pixel's ray is in front of or on plane i),
i.e. ``depth <= d_i``. The encoder has five blocks with 7x7, 5x5, 3x3, 3x3 and
3x3 kernels, each a stride-1 then a stride-2 convolution (BN + ReLU), as in
MVDepthNet. Four skip connections feed a decoder that predicts sigmoid masks
at four scales (1/8, 1/4, 1/2, 1), each coarser mask feeding the next stage.

With ``cost="absdiff"`` the input also carries, per plane, the mean over RGB
of ``|reference - warp|``: a matching cost the first convolution cannot form
from the images themselves (it is linear in them), as in MVDepthNet's cost
volume. Its weights start at zero when older weights are widened to it
(:func:`widen_first_conv`), so the network starts as the one it came from.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from maskmvs_ros.core.networks.blocks import conv_bn, crop_to, pad_to_multiple, scaled, upsample_to

__all__ = ["MaskNet", "MASKNET_COSTS", "absdiff_cost", "masknet_in_channels", "widen_first_conv"]

_ENC = (128, 256, 512, 512, 512)
_DEC = (512, 512, 256, 128, 64)
_KERNELS = (7, 5, 3, 3, 3)
MASKNET_COSTS = ("none", "absdiff")
"""MaskNet's extra input per plane: none, or :func:`absdiff_cost`."""


def absdiff_cost(ref_b3hw: torch.Tensor, warped_bd3hw: torch.Tensor) -> torch.Tensor:
    """(B, D, H, W): per plane the mean over RGB of ``|reference - warp|``, in normalised image units."""
    return (warped_bd3hw - ref_b3hw.unsqueeze(1)).abs().mean(dim=2)


def widen_first_conv(state: dict[str, torch.Tensor], c_in: int) -> dict[str, torch.Tensor]:
    """A MaskNet state dict whose first convolution takes ``c_in`` channels: the added ones with zero weights.

    For weights trained without the cost channels; the widened network gives
    the same masks as the one it came from.
    """
    key = "encoder.0.0.0.weight"  # block 0, its stride-1 conv_bn, the convolution
    w = state[key]
    if w.shape[1] > c_in:
        raise ValueError(f"{key}: has {w.shape[1]} input channels, cannot narrow it to {c_in}")
    out = dict(state)
    out[key] = torch.cat([w, w.new_zeros(w.shape[0], c_in - w.shape[1], *w.shape[2:])], dim=1)
    return out


def masknet_in_channels(num_planes: int, cost: str) -> int:
    """MaskNet's input channels: reference RGB, each plane's warped RGB and, with ``absdiff``, each plane's cost."""
    return 3 * (1 + num_planes) + (num_planes if cost == "absdiff" else 0)


class MaskNet(nn.Module):
    """MaskNet with input ``3 (1 + D)`` channels (``4 D + 3`` with ``cost="absdiff"``) and ``D`` output masks.

    Args:
        num_planes: D, the number of depth planes.
        width: channel multiplier; 1.0 is the paper's 128-256-512-512-512.
        cost: ``none`` or ``absdiff`` (D more input channels, :func:`absdiff_cost`).

    ``forward(ref_b3hw, warped_bd3hw)`` takes the normalised reference image
    and the neighbour warped through all D planes. Any H, W works: inputs are
    padded to a multiple of ``pad_multiple`` (at least :attr:`MIN_PAD_MULTIPLE`,
    32, what the five stride-2 stages need; weights keep the value they were
    trained with) and outputs cropped back; ``memory_format`` is the layout the
    padded input takes (channels_last for bf16 inference). In eval mode it
    returns the finest masks (B, D, H, W); in training mode a list of masks
    from finest to coarsest.
    """

    MIN_PAD_MULTIPLE = 2 ** len(_ENC)
    memory_format = torch.contiguous_format

    def __init__(
        self, num_planes: int = 16, width: float = 1.0, pad_multiple: int = MIN_PAD_MULTIPLE, cost: str = "none"
    ) -> None:
        super().__init__()
        if pad_multiple % self.MIN_PAD_MULTIPLE:
            raise ValueError(f"pad_multiple: must be a multiple of {self.MIN_PAD_MULTIPLE} px, got {pad_multiple}")
        if cost not in MASKNET_COSTS:
            raise ValueError(f"cost: expected 'none' or 'absdiff', got {cost!r}")
        self.num_planes = num_planes
        self.pad_multiple = pad_multiple
        self.cost = cost
        enc = [scaled(c, width) for c in _ENC]
        dec = [scaled(c, width) for c in _DEC]
        c_in = self.in_channels = masknet_in_channels(num_planes, cost)
        blocks = []
        for c_out, k in zip(enc, _KERNELS):
            blocks.append(nn.Sequential(conv_bn(c_in, c_out, k, 1), conv_bn(c_out, c_out, k, 2)))
            c_in = c_out
        self.encoder = nn.ModuleList(blocks)
        D = num_planes
        # Decoder stage s upsamples, concatenates the skip (and the coarser mask), convolves.
        self.up4, self.iconv4 = conv_bn(enc[4], dec[0], 3), conv_bn(dec[0] + enc[3], dec[0], 3)
        self.up3, self.iconv3 = conv_bn(dec[0], dec[1], 3), conv_bn(dec[1] + enc[2], dec[1], 3)
        self.up2, self.iconv2 = conv_bn(dec[1], dec[2], 3), conv_bn(dec[2] + enc[1] + D, dec[2], 3)
        self.up1, self.iconv1 = conv_bn(dec[2], dec[3], 3), conv_bn(dec[3] + enc[0] + D, dec[3], 3)
        self.up0, self.iconv0 = conv_bn(dec[3], dec[4], 3), conv_bn(dec[4] + D, dec[4], 3)
        self.mask3 = nn.Conv2d(dec[1], D, 3, padding=1)
        self.mask2 = nn.Conv2d(dec[2], D, 3, padding=1)
        self.mask1 = nn.Conv2d(dec[3], D, 3, padding=1)
        self.mask0 = nn.Conv2d(dec[4], D, 3, padding=1)

    @staticmethod
    def _up(x: torch.Tensor) -> torch.Tensor:
        return nn.functional.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)

    def forward(self, ref_b3hw: torch.Tensor, warped_bd3hw: torch.Tensor) -> torch.Tensor | list[torch.Tensor]:
        """Predict masks; see the class docstring for shapes."""
        B, _, H, W = ref_b3hw.shape
        if warped_bd3hw.shape[:2] != (B, self.num_planes) or warped_bd3hw.shape[-2:] != (H, W):
            raise ValueError(
                f"warped_bd3hw: expected ({B}, {self.num_planes}, 3, {H}, {W}), got {tuple(warped_bd3hw.shape)}"
            )
        parts = [ref_b3hw, warped_bd3hw.reshape(B, -1, H, W)]
        if self.cost == "absdiff":
            parts.append(absdiff_cost(ref_b3hw, warped_bd3hw).to(ref_b3hw.dtype))
        x = torch.cat(parts, dim=1)
        x = pad_to_multiple(x, self.pad_multiple).contiguous(memory_format=self.memory_format)
        return self.forward_padded(x, H, W)

    def forward_padded(self, x_bchw: torch.Tensor, H: int, W: int) -> torch.Tensor | list[torch.Tensor]:
        """:meth:`forward` from its padded input: reference, warped (then cost) channels, replicate-padded, any layout.

        ``x_bchw`` is (B, :attr:`in_channels`, Hp, Wp) (or the layout its first convolution was reordered for,
        :func:`~maskmvs_ros.core.methods.maskmvs.interleave_first_conv`) with Hp, Wp the multiples of
        ``pad_multiple`` at or above the image size H x W (px).
        """
        x = x_bchw
        skips = []
        for block in self.encoder:
            x = block(x)
            skips.append(x)
        e1, e2, e3, e4, e5 = skips
        d = self.iconv4(torch.cat([self.up4(self._up(e5)), e4], 1))
        d = self.iconv3(torch.cat([self.up3(self._up(d)), e3], 1))
        m3 = torch.sigmoid(self.mask3(d))
        d = self._up(d)
        d = self.iconv2(torch.cat([self.up2(d), e2, upsample_to(m3, d)], 1))
        m2 = torch.sigmoid(self.mask2(d))
        d = self._up(d)
        d = self.iconv1(torch.cat([self.up1(d), e1, upsample_to(m2, d)], 1))
        m1 = torch.sigmoid(self.mask1(d))
        d = self._up(d)
        d = self.iconv0(torch.cat([self.up0(d), upsample_to(m1, d)], 1))
        m0 = torch.sigmoid(self.mask0(d))
        if not self.training:
            return crop_to(m0, H, W)
        return [crop_to(m0, H, W)] + [crop_to(m, -(-H // 2**s), -(-W // 2**s)) for s, m in ((1, m1), (2, m2), (3, m3))]
