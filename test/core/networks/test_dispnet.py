"""DispNet: layer layout (paper Sec. 3.3), output shapes at several sizes, determinism."""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn

from maskmvs_ros.core.networks import DispNet

D = 16
SIZES = [(240, 320), (480, 640), (97, 131)]  # (H, W) px; the last one is odd and not a multiple of 64


def _ceil_div(a: int, b: int) -> int:
    return -(-a // b)


@pytest.fixture(scope="module")
def nets() -> dict[float, DispNet]:
    torch.manual_seed(0)
    return {1.0: DispNet(D, 1.0), 0.25: DispNet(D, 0.25)}


def _inputs(h: int, w: int, batch: int = 1, seed: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, 3, h, w, generator=g), torch.rand(batch, D, h, w, generator=g)


def _first_convs(net: DispNet) -> list[nn.Conv2d]:
    """The strided first convolution of each of the six encoder stages."""
    return [stage[0][0] for stage in net.encoder]


class TestLayout:
    def test_width_1_encoder(self, nets) -> None:
        convs = _first_convs(nets[1.0])
        assert len(convs) == 6
        assert [c.out_channels for c in convs] == [64, 128, 256, 512, 512, 1024]
        assert [c.kernel_size[0] for c in convs] == [7, 5, 3, 3, 3, 3]
        assert all(c.stride[0] == 2 for c in convs)
        assert convs[0].in_channels == 3 + D

    def test_input_channels_follow_D(self) -> None:
        assert _first_convs(DispNet(8, 0.25))[0].in_channels == 3 + 8

    def test_leaky_relu_and_six_heads(self, nets) -> None:
        net = nets[0.25]
        acts = [m for m in net.encoder.modules() if isinstance(m, (nn.ReLU, nn.LeakyReLU))]
        assert acts and all(isinstance(a, nn.LeakyReLU) for a in acts)
        assert all(isinstance(up[1], nn.LeakyReLU) for up in net.upconvs)
        assert len(net.heads) == 6

    def test_rejects_wrong_masks(self, nets) -> None:
        ref, masks = _inputs(32, 32)
        with pytest.raises(ValueError, match="masks_bdhw"):
            nets[0.25].eval()(ref, masks[:, :5])


class TestShapes:
    @pytest.mark.parametrize("width", [1.0, 0.25])
    @pytest.mark.parametrize(("h", "w"), SIZES)
    def test_eval_output(self, nets, width: float, h: int, w: int) -> None:
        net = nets[width].eval()
        ref, masks = _inputs(h, w)
        with torch.inference_mode():
            inv = net(ref, masks)
        assert isinstance(inv, torch.Tensor)
        assert inv.shape == (1, 1, h, w)
        assert torch.all(inv >= 0), "ReLU head: inverse depth is non-negative"

    @pytest.mark.parametrize(("width", "h", "w"), [(0.25, 240, 320), (0.25, 97, 131), (1.0, 97, 131)])
    def test_training_output_every_scale(self, nets, width: float, h: int, w: int) -> None:
        net = nets[width].train()
        ref, masks = _inputs(h, w)
        try:
            with torch.no_grad():
                preds = net(ref, masks)
        finally:
            net.eval()
        assert isinstance(preds, list) and len(preds) == 6, "six scales, finest first"
        for s, p in enumerate(preds):
            assert p.shape == (1, 1, _ceil_div(h, 2**s), _ceil_div(w, 2**s)), f"scale {s}"

    def test_fresh_heads_start_at_the_initial_inverse_depth(self) -> None:
        """With zero weights the ReLU head outputs its bias: init_inv_depth (1/m), alive, not 0."""
        net = DispNet(4, 0.25, init_inv_depth=0.3).eval()
        for head in net.heads:
            nn.init.zeros_(head.conv.weight)
        with torch.inference_mode():
            inv = net(torch.randn(1, 3, 40, 56), torch.rand(1, 4, 40, 56))
        torch.testing.assert_close(inv, torch.full_like(inv, 0.3))


class TestDeterminism:
    @pytest.mark.parametrize("width", [1.0, 0.25])
    def test_same_input_same_output(self, nets, width: float) -> None:
        net = nets[width].eval()
        ref, masks = _inputs(61, 83)
        with torch.inference_mode():
            a = net(ref, masks)
            b = net(ref.clone(), masks.clone())
        assert torch.equal(a, b)
