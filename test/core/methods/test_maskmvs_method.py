"""The MaskMVS inference model: BatchNorm folding, padding, precision and layout."""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn

from maskmvs_ros.core.estimator_config import ModelConfig
from maskmvs_ros.core.geometry.warp import rgbw_buffer
from maskmvs_ros.core.methods import MaskMVSMethod
from maskmvs_ros.core.methods.maskmvs import dispnet_input, inference_model, interleave_first_conv, masknet_input
from maskmvs_ros.core.model import MaskMVSModel
from maskmvs_ros.core.networks import DispNet, MaskNet
from maskmvs_ros.core.networks.blocks import pad_to_multiple
from maskmvs_ros.core.networks.masknet import absdiff_cost
from maskmvs_ros.core.precision import Precision, cpu_bf16_convolutions, cpu_bf16_units
from maskmvs_ros.errors import ConfigError

CPU = torch.device("cpu")


@pytest.fixture(scope="module")
def model() -> MaskMVSModel:
    """A width-0.25 model whose BatchNorms have non-trivial statistics and affine parameters."""
    torch.manual_seed(0)
    m = MaskMVSModel(ModelConfig(planes_m=[0.6, 1.0, 1.7, 3.0, 5.0, 9.0], height=96, width=128))
    for bn in (x for x in m.modules() if isinstance(x, nn.BatchNorm2d)):
        bn.running_mean.uniform_(-0.5, 0.5)
        bn.running_var.uniform_(0.5, 2.0)
        bn.weight.data.uniform_(0.5, 1.5)
        bn.bias.data.uniform_(-0.2, 0.2)
    return m.eval()


def _inputs(h: int, w: int, n: int = 2, d: int = 6) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    return torch.randn(1, 3, h, w, generator=g), torch.randn(1, n, d, 3, h, w, generator=g)


def test_padding_multiples_follow_the_stride_2_stages() -> None:
    assert MaskNet.MIN_PAD_MULTIPLE == 32 and DispNet.pad_multiple == 64
    assert MaskNet(4, 0.1).pad_multiple == 32
    with pytest.raises(ValueError, match="multiple of 32"):
        MaskNet(4, 0.1, pad_multiple=48)


def test_weights_keep_the_padding_they_were_trained_with() -> None:
    """Weights files before ``masknet_pad_multiple`` existed were trained with 64 (measured on TUM
    cabinet: L1-rel 0.187 with 64, 0.218 with 32 at 160x128).
    """
    from maskmvs_ros.core.estimator_config import from_dict

    assert from_dict(ModelConfig, {}).masknet_pad_multiple == 64
    assert MaskMVSModel(ModelConfig(masknet_pad_multiple=32)).masknet.pad_multiple == 32
    with pytest.raises(ConfigError, match="masknet_pad_multiple: must be a positive multiple of 32 px, got 40"):
        ModelConfig(masknet_pad_multiple=40).validate()


@pytest.mark.parametrize(("h", "w"), [(64, 96), (37, 53)])
def test_folded_fp32_model_matches_the_training_model(model: MaskMVSModel, h: int, w: int) -> None:
    folded = inference_model(model, Precision.FP32, CPU)
    assert not any(isinstance(x, nn.BatchNorm2d) for x in folded.modules())
    assert any(isinstance(x, nn.BatchNorm2d) for x in model.modules()), "the source model is left as it was"
    ref, warped = _inputs(h, w)
    with torch.inference_mode():
        masks, inv = model(ref, warped)
        masks_f, inv_f = folded(ref, warped)
    torch.testing.assert_close(masks_f, masks, atol=2e-5, rtol=0)
    torch.testing.assert_close(inv_f, inv, atol=2e-5, rtol=1e-4)


def test_bf16_model_is_bf16_and_channels_last(model: MaskMVSModel) -> None:
    m = inference_model(model, Precision.BF16, CPU)
    convs = [x for x in m.modules() if isinstance(x, (nn.Conv2d, nn.ConvTranspose2d))]
    assert all(c.weight.dtype == torch.bfloat16 for c in convs)
    assert all(c.weight.is_contiguous(memory_format=torch.channels_last) for c in convs)
    assert m.masknet.memory_format is torch.channels_last and m.dispnet.memory_format is torch.channels_last


@pytest.mark.skipif(cpu_bf16_units() is None, reason="needs a CPU with bf16 units")
def test_bf16_method_outputs_float32_close_to_fp32(model: MaskMVSModel) -> None:
    ref, warped = _inputs(64, 80)
    valid = torch.ones(1, 2, 6, 64, 80, dtype=torch.bool)
    planes = torch.tensor(model.config.planes_m)
    with torch.inference_mode():
        a = MaskMVSMethod(model, Precision.FP32, CPU).infer(ref, warped, valid, planes)
        b = MaskMVSMethod(model, Precision.BF16, CPU).infer(ref, warped, valid, planes)
    assert b.inv_depth_b1hw.dtype == torch.float32 and b.masks_bdhw.dtype == torch.float32
    assert (b.masks_bdhw - a.masks_bdhw).abs().mean() < 0.01
    assert ((b.inv_depth_b1hw - a.inv_depth_b1hw).abs() / a.inv_depth_b1hw.clamp_min(1e-3)).mean() < 0.02


@pytest.mark.parametrize("precision", [Precision.FP32, Precision.BF16])
def test_cost_channel_weights_run_through_masknets_own_input(model: MaskMVSModel, precision: Precision) -> None:
    """A model with cost channels keeps its masks through the method (bf16: the one-pass input with the costs)."""
    from maskmvs_ros.core.model import with_masknet_cost

    wide = with_masknet_cost(model, "absdiff").eval()
    with torch.no_grad():
        w = wide.masknet.encoder[0][0][0].weight
        # the cost channels count, each plane's its own (a swap of two planes' costs would change the masks)
        w[:, -6:] = 0.3 + torch.randn(w[:, -6:].shape, generator=torch.Generator().manual_seed(7))
    ref, warped = _inputs(64, 80)
    valid = torch.ones(1, 2, 6, 64, 80, dtype=torch.bool)
    planes = torch.tensor(model.config.planes_m)
    method = MaskMVSMethod(wide, precision, CPU)
    assert method._one_pass_input == (precision is Precision.BF16)
    own = MaskMVSMethod(wide, precision, CPU)
    own.model = inference_model(wide, precision, CPU)  # MaskNet's own concatenation, in the same precision
    own._one_pass_input = False
    with torch.inference_mode():
        out = method.infer(ref, warped, valid, planes)
        masks = own.infer(ref, warped, valid, planes).masks_bdhw
        plain = MaskMVSMethod(model, Precision.FP32, CPU).infer(ref, warped, valid, planes)
    assert (out.masks_bdhw - masks).abs().mean() < (2e-6 if precision is Precision.FP32 else 1e-3)  # a swap: 3e-3
    assert (out.masks_bdhw - plain.masks_bdhw).abs().mean() > 0.05, "the cost channels change the masks"


def test_auto_must_be_resolved_first(model: MaskMVSModel) -> None:
    with pytest.raises(ValueError, match="resolve Precision.AUTO"):
        MaskMVSMethod(model, Precision.AUTO, CPU)


def _interleaved(ref: torch.Tensor, warped: torch.Tensor, multiple: int, cost: str = "none") -> torch.Tensor:
    """MaskNet's own cat + replicate pad, reordered to four channels per plane (reference in planes 0-2's fourth;
    with ``cost`` the costs of planes 3 and up in their fourth, those of planes 0-2 in a last group of four).
    """
    B, N, D, C, h, w = warped.shape
    parts = [ref.unsqueeze(1).expand(B, N, C, h, w), warped.reshape(B, N, D * C, h, w)]
    if cost == "absdiff":
        parts.append(absdiff_cost(parts[0].flatten(0, 1), warped.flatten(0, 1)).unflatten(0, (B, N)))
    own = pad_to_multiple(torch.cat(parts, 2).flatten(0, 1), multiple)
    groups = D + (cost == "absdiff")
    out = torch.zeros(B * N, groups, 4, *own.shape[-2:])
    out[:, :D, :3] = own[:, 3 : 3 + 3 * D].unflatten(1, (D, 3))
    out[:, :3, 3] = own[:, :3]
    if cost == "absdiff":
        out[:, 3:D, 3] = own[:, 3 + 3 * D + 3 :]
        out[:, D, :3] = own[:, 3 + 3 * D : 3 + 3 * D + 3]
    return out.flatten(1, 2)


@pytest.mark.parametrize(("h", "w"), [(64, 96), (37, 53)])
@pytest.mark.parametrize("opencv", [False, True], ids=["any-warp", "opencv-warp"])
@pytest.mark.parametrize("cost", ["none", "absdiff"])
def test_one_pass_masknet_input_interleaves_masknets_own_concatenation(h: int, w: int, opencv: bool, cost: str) -> None:
    """Four channels per plane, replicate-padded to 64, channels_last: the same values as MaskNet's cat + pad.

    ``opencv``: the warp's own RGBW buffer (the 64-bit transpose); without cost channels its fourth channels
    are never read as values (planes 3 and up: zero weights), so only the rest is compared there.
    """
    ref, warped = _inputs(h, w)
    if opencv:
        rgbw = torch.rand(*warped.shape[:3], h, w, 4, generator=torch.Generator().manual_seed(3))
        warped = rgbw[..., :3].permute(0, 1, 2, 5, 3, 4)
        assert rgbw_buffer(warped) is not None
    # bf16 values in, so the costs of both paths come from the same numbers
    ref, warped = ref.to(torch.bfloat16).float(), warped.to(torch.bfloat16).float()
    if opencv:
        warped = rgbw.to(torch.bfloat16).float()[..., :3].permute(0, 1, 2, 5, 3, 4)
        assert rgbw_buffer(warped) is not None
    x = masknet_input(ref, warped, 64, torch.bfloat16, cost)
    expected = _interleaved(ref, warped, 64, cost).to(torch.bfloat16)
    assert x.shape == expected.shape and x.is_contiguous(memory_format=torch.channels_last)
    D = warped.shape[2]
    used = torch.ones(x.shape[1], dtype=torch.bool)
    if cost == "none":
        used[4 * 3 + 3 :: 4] = False
    assert torch.equal(x[:, used], expected[:, used])
    if not opencv:
        assert torch.equal(x, expected)
    assert x.shape[1] == 4 * D + (4 if cost == "absdiff" else 0)


@pytest.mark.parametrize("cost", ["none", "absdiff"])
def test_interleaved_first_conv_is_masknets_convolution(cost: str) -> None:
    """The reordered first convolution on the interleaved input = the original on MaskNet's concatenation."""
    torch.manual_seed(4)
    net = MaskNet(6, 0.25, cost=cost).eval()
    ref, warped = _inputs(32, 64)
    block = net.encoder[0][0]  # convolution, BatchNorm, ReLU
    B, N, D, C, h, w = warped.shape
    parts = [ref.unsqueeze(1).expand(B, N, C, h, w), warped.reshape(B, N, D * C, h, w)]
    if cost == "absdiff":
        parts.append(absdiff_cost(parts[0].flatten(0, 1), warped.flatten(0, 1)).unflatten(0, (B, N)))
    expected = block(torch.cat(parts, 2).flatten(0, 1))
    interleave_first_conv(net, D)
    got = block(_interleaved(ref, warped, 1, cost))
    torch.testing.assert_close(got, expected, atol=1e-4, rtol=1e-4)
    assert block[0].in_channels == net.in_channels == 4 * D + (4 if cost == "absdiff" else 0)
    with pytest.raises(ValueError, match="do not fit D=6 planes"):
        interleave_first_conv(net, D)  # twice: already reordered


def test_one_pass_input_refuses_an_unknown_cost() -> None:
    ref, warped = _inputs(8, 8)
    with pytest.raises(ValueError, match="cost: expected one of none, absdiff, got 'ncc'"):
        masknet_input(ref, warped, 32, torch.bfloat16, "ncc")


@pytest.mark.skipif(not cpu_bf16_convolutions(), reason="oneDNN runs no bf16 convolutions on this CPU")
def test_bf16_method_fuses_masknets_relus_with_the_same_masks(model: MaskMVSModel, monkeypatch) -> None:
    import maskmvs_ros.core.methods.maskmvs as maskmvs_module

    fused = MaskMVSMethod(model, Precision.BF16, CPU)
    n_fused = sum(type(x).__name__ == "_FusedConvReLU" for x in fused.model.masknet.modules())
    relus = sum(isinstance(x, nn.ReLU) for x in model.masknet.modules())
    if torch.backends.mkldnn.is_available():
        assert n_fused == relus > 0
    monkeypatch.setattr(maskmvs_module, "fuse_activations", lambda m: m)
    plain = MaskMVSMethod(model, Precision.BF16, CPU)
    ref, warped = _inputs(64, 80)
    with torch.inference_mode():
        assert torch.equal(fused.masks(ref, warped), plain.masks(ref, warped))


@pytest.mark.parametrize(("h", "w"), [(64, 96), (37, 53)])
def test_one_pass_dispnet_input_equals_dispnets_own_concatenation(h: int, w: int) -> None:
    ref, _ = _inputs(h, w)
    masks = torch.rand(1, 6, h, w, generator=torch.Generator().manual_seed(2))
    x = dispnet_input(ref, masks, 64, torch.bfloat16)
    own = pad_to_multiple(torch.cat([ref, masks], dim=1), 64).to(torch.bfloat16)
    assert x.shape == own.shape and x.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(x, own)


def test_bf16_one_pass_inputs_give_the_networks_own_results(model: MaskMVSModel) -> None:
    """The bf16 method's interleaved input buffers and reordered first convolution change only the order of
    the first convolution's sums: masks and inverse depth as the networks' own concatenation gives them.
    """
    method = MaskMVSMethod(model, Precision.BF16, CPU)
    own = MaskMVSMethod(model, Precision.BF16, CPU, compile=False)
    own.model = inference_model(model, Precision.BF16, CPU)  # 51-channel first convolution
    own._one_pass_input = False
    ref, warped = _inputs(37, 53)
    with torch.inference_mode():
        masks = method.masks(ref, warped)
        masks_own = own.masks(ref, warped)
        assert (masks.float() - masks_own.float()).abs().max() < 0.02
        assert (masks.float() - masks_own.float()).abs().mean() < 1e-3
        torch.testing.assert_close(
            method.inverse_depth(ref, masks).float(), own.inverse_depth(ref, masks).float(), atol=0, rtol=0
        )
