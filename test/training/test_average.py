"""``maskmvs train average``: the tensor-by-tensor mean of weights files, refused for files that don't fit."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import pytest
import torch

from maskmvs_ros.cli.main import main
from maskmvs_ros.core.estimator_config import ModelConfig
from maskmvs_ros.core.model import MaskMVSModel, load_weights, read_weights_metadata, save_weights

SMALL = ModelConfig(masknet_width=0.05, dispnet_width=0.05, height=32, width=48)


def _weights(path: Path, seed: int, config: ModelConfig = SMALL) -> Path:
    """Weights of a model with random parameters and BatchNorm statistics (``seed``)."""
    torch.manual_seed(seed)
    model = MaskMVSModel(config)
    with torch.no_grad():
        for name, t in model.state_dict().items():
            if t.is_floating_point():
                t.copy_(torch.rand_like(t) + 0.5 if "running_var" in name else torch.randn_like(t))
            else:
                t.fill_(seed)  # BatchNorm's batch counters
    return save_weights(path, model, provenance={"step": seed})


def test_average_is_the_mean_of_every_tensor(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ins = [_weights(tmp_path / f"w{i}.safetensors", seed) for i, seed in enumerate((1, 2, 3))]
    out = tmp_path / "soup.safetensors"
    assert main(["train", "average", *map(str, ins), "--out", str(out)]) == 0
    assert "the mean of 3 files" in capsys.readouterr().out
    states = [load_weights(p).state_dict() for p in ins]
    soup = load_weights(out).state_dict()
    floats = [k for k, t in soup.items() if t.is_floating_point()]
    assert any("running_mean" in k for k in floats)  # BatchNorm statistics are averaged too
    for key in floats:
        mean = sum(s[key].double() for s in states) / 3
        assert torch.allclose(soup[key].double(), mean, rtol=1e-3, atol=1e-3), key  # fp16 in the file
    counters = [k for k, t in soup.items() if not t.is_floating_point()]
    assert counters and all(torch.equal(soup[k], states[0][k]) for k in counters)  # the first file's
    cfg, prov = read_weights_metadata(out)
    assert dataclasses.asdict(cfg) == dataclasses.asdict(SMALL)
    parts = prov["average_of"]
    assert [p["path"] for p in parts] == [str(p) for p in ins]
    assert [p["provenance"] for p in parts] == [{"step": 1}, {"step": 2}, {"step": 3}]
    assert [p["sha256"] for p in parts] == [hashlib.sha256(p.read_bytes()).hexdigest() for p in ins]


def test_average_refuses_what_it_cannot_average(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _weights(tmp_path / "a.safetensors", 1)
    b = _weights(tmp_path / "b.safetensors", 2, dataclasses.replace(SMALL, height=64, width=96))
    out = tmp_path / "soup.safetensors"
    assert main(["train", "average", str(a), str(b), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "height: file 64 vs requested 32" in err and "b.safetensors" in err and not out.exists()
    assert main(["train", "average", str(a), "--out", str(out)]) == 2
    assert "at least 2" in capsys.readouterr().err
    assert main(["train", "average", str(a), str(tmp_path / "missing.safetensors"), "--out", str(out)]) == 2
    assert "missing.safetensors" in capsys.readouterr().err and not out.exists()
    assert main(["train", "average", str(a), str(a), "--out", str(tmp_path), "--overwrite"]) == 2
    assert "is a directory" in capsys.readouterr().err
    out.write_bytes(b"keep")
    assert main(["train", "average", str(a), str(a), "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err and out.read_bytes() == b"keep"
    assert main(["train", "average", str(a), str(a), "--out", str(out), "--overwrite"]) == 0
    same, soup = load_weights(a).state_dict(), load_weights(out).state_dict()
    assert all(torch.equal(soup[k], t) for k, t in same.items())  # the mean of one file twice is that file


def test_a_file_without_cost_channels_joins_one_with_them_widened(tmp_path: Path) -> None:
    """The mean of weights without and with MaskNet cost channels: the first's cost weights count as zero."""
    plain = _weights(tmp_path / "plain.safetensors", 1)
    cost = _weights(tmp_path / "cost.safetensors", 2, dataclasses.replace(SMALL, masknet_cost="absdiff"))
    out = tmp_path / "soup.safetensors"
    assert main(["train", "average", str(plain), str(cost), "--out", str(out)]) == 0
    assert read_weights_metadata(out)[0].masknet_cost == "absdiff"
    key, c = "masknet.encoder.0.0.0.weight", 3 * (1 + SMALL.num_planes)
    a, b, soup = (load_weights(p).state_dict()[key].double() for p in (plain, cost, out))
    torch.testing.assert_close(soup[:, :c], (a + b[:, :c]) / 2, rtol=1e-3, atol=1e-3)
    torch.testing.assert_close(soup[:, c:], b[:, c:] / 2, rtol=1e-3, atol=1e-3)
    assert main(["train", "average", str(cost), str(plain), "--out", str(out), "--overwrite"]) == 0  # either order
    torch.testing.assert_close(load_weights(out).state_dict()[key].double(), soup, rtol=1e-3, atol=1e-3)
    other = _weights(tmp_path / "other.safetensors", 3, dataclasses.replace(SMALL, masknet_cost="absdiff", height=64))
    assert main(["train", "average", str(plain), str(other), "--out", str(out), "--overwrite"]) == 2
