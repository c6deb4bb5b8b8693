"""The MaskMVS model (MaskNet + DispNet) and its safetensors weights files."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from maskmvs_ros.core.estimator_config import ModelConfig
from maskmvs_ros.core.model import (
    FORMAT,
    MaskMVSModel,
    default_weights_path,
    load_weights,
    read_weights_metadata,
    save_weights,
    with_masknet_cost,
)
from maskmvs_ros.errors import ConfigError, WeightsError

CFG = ModelConfig(planes_m=[0.8, 1.5, 3.0, 6.0], masknet_width=0.125, dispnet_width=0.125, height=32, width=48)
H, W, N = 32, 48, 2


@pytest.fixture(scope="module")
def model() -> MaskMVSModel:
    torch.manual_seed(0)
    m = MaskMVSModel(dataclasses.replace(CFG)).eval()
    with torch.no_grad():  # non-trivial BN statistics, so a lost buffer would show
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.running_mean.uniform_(-0.1, 0.1)
                mod.running_var.uniform_(0.5, 1.5)
    return m


def _inputs(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(1, 3, H, W, generator=g), torch.randn(1, N, CFG.num_planes, 3, H, W, generator=g)


class TestModel:
    def test_eval_outputs(self, model: MaskMVSModel) -> None:
        ref, warped = _inputs()
        with torch.inference_mode():
            masks, inv = model(ref, warped)
        assert masks.shape == (1, CFG.num_planes, H, W) and inv.shape == (1, 1, H, W)

    def test_masks_are_the_mean_over_neighbours(self, model: MaskMVSModel) -> None:
        ref, warped = _inputs()
        with torch.inference_mode():
            masks, inv = model(ref, warped)
            each = [model.masknet(ref, warped[:, n]) for n in range(N)]
            inv_expected = model.dispnet(ref, torch.stack(each).mean(0))
        torch.testing.assert_close(masks, torch.stack(each).mean(0), atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(inv, inv_expected, atol=1e-5, rtol=1e-4)

    def test_training_outputs_are_lists_over_scales(self, model: MaskMVSModel) -> None:
        ref, warped = (x.expand(2, *x.shape[1:]) for x in _inputs())  # BN needs 2 values at the 1x1 scale
        model.train()
        try:
            with torch.no_grad():
                masks, inv = model(ref, warped)
        finally:
            model.eval()
        assert [tuple(m.shape) for m in masks] == [(2, 4, 32, 48), (2, 4, 16, 24), (2, 4, 8, 12), (2, 4, 4, 6)]
        assert [tuple(p.shape[-2:]) for p in inv] == [(32, 48), (16, 24), (8, 12), (4, 6), (2, 3), (1, 2)]

    def test_invalid_config_is_refused(self) -> None:
        with pytest.raises(Exception, match="masknet_width"):
            MaskMVSModel(dataclasses.replace(CFG, masknet_width=-1.0))


class TestCostChannels:
    def test_widening_keeps_masks_and_depth(self, model: MaskMVSModel) -> None:
        wide = with_masknet_cost(model, "absdiff").eval()
        assert wide.config.masknet_cost == "absdiff" and model.config.masknet_cost == "none"
        assert wide.masknet.in_channels == model.masknet.in_channels + CFG.num_planes
        ref, warped = _inputs()
        with torch.inference_mode():
            for a, b in zip(wide(ref, warped), model(ref, warped)):
                torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-6)
        assert with_masknet_cost(wide, "absdiff") is wide

    def test_cost_config_is_checked_and_kept_in_the_file(self, model: MaskMVSModel, tmp_path: Path) -> None:
        with pytest.raises(ConfigError, match="model.masknet_cost: expected one of none, absdiff, got 'ncc'"):
            dataclasses.replace(CFG, masknet_cost="ncc").validate()
        wide = with_masknet_cost(model, "absdiff")
        path = save_weights(tmp_path / "wide.safetensors", wide, half=False)
        assert read_weights_metadata(path)[0].masknet_cost == "absdiff"
        back = load_weights(path).eval()
        ref, warped = _inputs(3)
        with torch.inference_mode():
            torch.testing.assert_close(back(ref, warped)[1], wide.eval()(ref, warped)[1])

    def test_weights_with_cost_channels_do_not_change_kind(self, model: MaskMVSModel) -> None:
        wide = with_masknet_cost(model, "absdiff")
        wide.config.masknet_cost = "other"  # as a future kind would read
        try:
            with pytest.raises(WeightsError, match="'other' cost channels cannot become 'absdiff'"):
                with_masknet_cost(wide, "absdiff")
        finally:
            wide.config.masknet_cost = "absdiff"


class TestWeightsFiles:
    def test_round_trip_full_precision(self, model: MaskMVSModel, tmp_path: Path) -> None:
        p = save_weights(tmp_path / "w.safetensors", model, provenance={"step": 12, "data": ["a", "b"]}, half=False)
        assert p == tmp_path / "w.safetensors" and list(tmp_path.iterdir()) == [p]
        loaded = load_weights(p)
        own, back = model.state_dict(), loaded.state_dict()
        assert own.keys() == back.keys()
        for k in own:
            assert torch.equal(own[k], back[k]), k
        ref, warped = _inputs(1)
        with torch.inference_mode():
            a = model(ref, warped)
            b = loaded.eval()(ref, warped)
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])

    def test_round_trip_half_precision(self, model: MaskMVSModel, tmp_path: Path) -> None:
        p = save_weights(tmp_path / "w16.safetensors", model)
        loaded = load_weights(p)
        for k, v in model.state_dict().items():
            w = loaded.state_dict()[k]
            assert w.dtype == v.dtype, k
            if v.is_floating_point():
                assert torch.equal(w, v.half().float()), k
            else:
                assert torch.equal(w, v), k
        assert p.stat().st_size < sum(v.numel() * v.element_size() for v in model.state_dict().values()) * 0.6

    def test_config_and_provenance_in_metadata(self, model: MaskMVSModel, tmp_path: Path) -> None:
        p = save_weights(tmp_path / "w.safetensors", model, provenance={"step": 12, "path": Path("/x")})
        cfg, prov = read_weights_metadata(p)
        assert dataclasses.asdict(cfg) == dataclasses.asdict(CFG)
        assert prov == {"step": 12, "path": "/x"}
        assert load_weights(p).config == cfg
        assert load_weights(p, config=dataclasses.replace(CFG)).config == cfg  # an equal config is fine

    def test_mismatched_config(self, model: MaskMVSModel, tmp_path: Path) -> None:
        p = save_weights(tmp_path / "w.safetensors", model)
        other = dataclasses.replace(CFG, dispnet_width=0.25, height=64)
        expected = r"dispnet_width: file 0.125 vs requested 0.25; height: file 32 vs requested 64"
        with pytest.raises(WeightsError, match=expected):
            load_weights(p, config=other)

    def test_tensors_that_do_not_fit_the_config(self, tmp_path: Path) -> None:
        """A file whose metadata claims one width but whose tensors have another."""
        wide = MaskMVSModel(dataclasses.replace(CFG, masknet_width=0.25))
        p = tmp_path / "lie.safetensors"
        tensors = {k: v.contiguous() for k, v in wide.state_dict().items()}
        meta = {"maskmvs_format": FORMAT, "maskmvs_config": json.dumps(dataclasses.asdict(CFG))}
        save_file(tensors, str(p), metadata=meta)
        with pytest.raises(WeightsError, match="do not fit the model config: shape of masknet"):
            load_weights(p)
        missing = {k: v for k, v in tensors.items() if not k.startswith("dispnet.")}
        save_file(missing, str(p), metadata=meta)
        with pytest.raises(WeightsError, match=r"missing \['dispnet"):
            load_weights(p)

    def test_missing_file(self, tmp_path: Path) -> None:
        with pytest.raises(WeightsError, match="does not exist"):
            load_weights(tmp_path / "none.safetensors")

    @pytest.mark.parametrize("how", ["garbage", "truncated", "empty"])
    def test_corrupt_file(self, model: MaskMVSModel, tmp_path: Path, how: str) -> None:
        p = save_weights(tmp_path / "w.safetensors", model)
        data = p.read_bytes()
        bad = {"garbage": b"\x07not a safetensors file" * 50, "truncated": data[: len(data) // 2], "empty": b""}
        p.write_bytes(bad[how])
        with pytest.raises(WeightsError, match="w.safetensors"):
            load_weights(p)

    def test_foreign_safetensors_file(self, tmp_path: Path) -> None:
        p = tmp_path / "foreign.safetensors"
        save_file({"x": torch.zeros(2)}, str(p))
        with pytest.raises(WeightsError, match=r"maskmvs_format is None, expected 'maskmvs_ros/1'"):
            load_weights(p)

    @pytest.mark.parametrize(
        ("config_json", "match"),
        [
            ("{not json", "bad maskmvs_config"),
            ('{"colour": 1}', "colour: unknown key"),
            ('{"height": 3}', "height"),
            ("[1, 2]", "JSON object"),
        ],
    )
    def test_bad_config_metadata(self, tmp_path: Path, config_json: str, match: str) -> None:
        p = tmp_path / "bad.safetensors"
        save_file({"x": torch.zeros(2)}, str(p), metadata={"maskmvs_format": FORMAT, "maskmvs_config": config_json})
        with pytest.raises(WeightsError, match=match):
            load_weights(p)

    def test_refuses_to_overwrite(self, model: MaskMVSModel, tmp_path: Path) -> None:
        p = save_weights(tmp_path / "w.safetensors", model)
        before = p.read_bytes()
        with pytest.raises(WeightsError, match="exists; pass --overwrite"):
            save_weights(p, model, provenance={"second": True})
        assert p.read_bytes() == before
        save_weights(p, model, provenance={"second": True}, overwrite=True)
        assert read_weights_metadata(p)[1] == {"second": True}
        assert sorted(x.name for x in tmp_path.iterdir()) == ["w.safetensors"]

    def test_default_weights_path(self) -> None:
        path = default_weights_path()
        assert path.name.endswith(".safetensors") and path.parent.name == "weights"
