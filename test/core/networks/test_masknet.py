"""MaskNet: layer layout (paper Sec. 3.2), output shapes at several sizes, determinism."""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn

from maskmvs_ros.core.networks import MaskNet
from maskmvs_ros.core.networks.masknet import absdiff_cost, widen_first_conv

D = 16
SIZES = [(240, 320), (480, 640), (97, 131)]  # (H, W) px; the last one is odd and not a multiple of 64


def _ceil_div(a: int, b: int) -> int:
    return -(-a // b)


@pytest.fixture(scope="module")
def nets() -> dict[float, MaskNet]:
    torch.manual_seed(0)
    return {1.0: MaskNet(D, 1.0), 0.25: MaskNet(D, 0.25)}


def _inputs(h: int, w: int, batch: int = 1, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, 3, h, w, generator=g), torch.randn(batch, D, 3, h, w, generator=g)


def _encoder_convs(net: MaskNet) -> list[nn.Conv2d]:
    return [m for block in net.encoder for m in block.modules() if isinstance(m, nn.Conv2d)]


class TestLayout:
    def test_width_1_channels_kernels_strides(self, nets) -> None:
        convs = _encoder_convs(nets[1.0])
        assert len(convs) == 10, "five blocks of a stride-1 and a stride-2 convolution"
        assert [c.out_channels for c in convs[1::2]] == [128, 256, 512, 512, 512]
        assert [c.out_channels for c in convs[0::2]] == [128, 256, 512, 512, 512]
        assert [c.kernel_size[0] for c in convs[0::2]] == [7, 5, 3, 3, 3]
        assert [c.stride[0] for c in convs] == [1, 2] * 5
        assert convs[0].in_channels == 3 * (1 + D)

    def test_input_channels_follow_D(self) -> None:
        assert _encoder_convs(MaskNet(8, 0.25))[0].in_channels == 3 * 9

    def test_width_scales_channels(self, nets) -> None:
        assert [c.out_channels for c in _encoder_convs(nets[0.25])[1::2]] == [32, 64, 128, 128, 128]

    def test_every_layer_has_batchnorm_and_relu(self, nets) -> None:
        for block in nets[0.25].encoder:
            for stage in block:
                assert isinstance(stage[1], nn.BatchNorm2d) and isinstance(stage[2], nn.ReLU)

    def test_rejects_wrong_volume(self, nets) -> None:
        ref, warped = _inputs(32, 32)
        with pytest.raises(ValueError, match="warped_bd3hw"):
            nets[0.25].eval()(ref, warped[:, :4])


class TestShapes:
    @pytest.mark.parametrize("width", [1.0, 0.25])
    @pytest.mark.parametrize(("h", "w"), SIZES)
    def test_eval_output(self, nets, width: float, h: int, w: int) -> None:
        net = nets[width].eval()
        ref, warped = _inputs(h, w)
        with torch.inference_mode():
            masks = net(ref, warped)
        assert isinstance(masks, torch.Tensor)
        assert masks.shape == (1, D, h, w)
        assert torch.all((masks >= 0) & (masks <= 1)), "sigmoid masks"

    @pytest.mark.parametrize(("width", "h", "w"), [(0.25, 240, 320), (0.25, 97, 131), (1.0, 97, 131)])
    def test_training_output_every_scale(self, nets, width: float, h: int, w: int) -> None:
        net = nets[width].train()
        ref, warped = _inputs(h, w)
        try:
            with torch.no_grad():
                masks = net(ref, warped)
        finally:
            net.eval()
        assert isinstance(masks, list) and len(masks) == 4, "four scales, finest first"
        for s, m in enumerate(masks):
            assert m.shape == (1, D, _ceil_div(h, 2**s), _ceil_div(w, 2**s)), f"scale {s}"


class TestDeterminism:
    @pytest.mark.parametrize("width", [1.0, 0.25])
    def test_same_input_same_output(self, nets, width: float) -> None:
        net = nets[width].eval()
        ref, warped = _inputs(61, 83)
        with torch.inference_mode():
            a = net(ref, warped)
            b = net(ref.clone(), warped.clone())
        assert torch.equal(a, b)

    def test_batch_items_are_independent_in_eval(self, nets) -> None:
        net = nets[0.25].eval()
        ref, warped = _inputs(64, 96, batch=2)
        with torch.inference_mode():
            both = net(ref, warped)
            second = net(ref[1:], warped[1:])
        torch.testing.assert_close(both[1:], second, atol=1e-5, rtol=1e-4)


class TestCostChannels:
    def test_absdiff_is_the_rgb_mean_of_each_planes_difference(self) -> None:
        ref, warped = _inputs(5, 7, batch=2)
        cost = absdiff_cost(ref, warped)
        assert cost.shape == (2, D, 5, 7)
        b, d, y, x = 1, 11, 3, 4
        expected = sum(abs(float(ref[b, c, y, x] - warped[b, d, c, y, x])) for c in range(3)) / 3
        assert float(cost[b, d, y, x]) == pytest.approx(expected, rel=1e-6)
        assert torch.all(absdiff_cost(ref, ref.unsqueeze(1).expand(2, D, 3, 5, 7)) == 0)

    def test_absdiff_adds_one_input_channel_per_plane(self) -> None:
        assert MaskNet(8, 0.25, cost="absdiff").in_channels == 3 * 9 + 8
        assert _encoder_convs(MaskNet(D, 0.25, cost="absdiff"))[0].in_channels == 3 * (1 + D) + D
        with pytest.raises(ValueError, match="cost: expected 'none' or 'absdiff', got 'ncc'"):
            MaskNet(D, 0.25, cost="ncc")

    def test_widened_weights_give_the_same_masks_and_then_see_the_cost(self, nets) -> None:
        plain = nets[0.25].eval()
        wide = MaskNet(D, 0.25, cost="absdiff").eval()
        wide.load_state_dict(widen_first_conv(plain.state_dict(), wide.in_channels))
        ref, warped = _inputs(64, 96)
        with torch.inference_mode():
            torch.testing.assert_close(wide(ref, warped), plain(ref, warped), atol=1e-6, rtol=0)
            first = wide.encoder[0][0][0]
            first.weight[:, -D:] = 0.05  # the cost channels now count
            assert not torch.allclose(wide(ref, warped), plain(ref, warped), atol=1e-3)

    def test_widening_never_narrows(self, nets) -> None:
        wide = MaskNet(D, 0.25, cost="absdiff")
        with pytest.raises(ValueError, match="has 67 input channels, cannot narrow it to 51"):
            widen_first_conv(wide.state_dict(), nets[0.25].in_channels)
