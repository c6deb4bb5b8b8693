"""Training pipeline: two stages, resume, export, init from weights, DDP with torchrun (tiny configs)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from maskmvs_ros.cli.main import main
from maskmvs_ros.core.estimator import DepthEstimator
from maskmvs_ros.core.estimator_config import EstimatorConfig, resolve_planes
from maskmvs_ros.core.geometry.warp import warp_to_planes
from maskmvs_ros.core.model import load_weights, read_weights_metadata
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.training import trainer as trainer_module
from maskmvs_ros.training.losses import inv_depth_l1, log_gradient_l1
from maskmvs_ros.training.train_config import DataSource, TrainPrecision, load_train_config
from maskmvs_ros.training.trainer import Trainer, _uses_bf16, build_stores

TINY = {
    "model": {"masknet_width": 0.05, "dispnet_width": 0.05, "height": 32, "width": 48},
    "planes": "inverse",
    "plane_min_depth_m": 0.5,
    "plane_max_depth_m": 8.0,
    "batch_size": 2,
    "neighbours": 2,
    "masknet_steps": 3,
    "dispnet_steps": 2,
    "joint_steps": 1,
    "checkpoint_every": 2,
    "eval_every": 3,
    "log_every": 1,
    "val_tuples": 2,
    "threads": 1,
    "data": [{"kind": "synthetic", "sequences": 2, "frames_per_sequence": 12, "seed": 5}],
    "val": [{"kind": "synthetic", "sequences": 1, "frames_per_sequence": 12, "seed": 99}],
}


def _config(tmp_path: Path, **overrides: object) -> Path:
    path = tmp_path / "train.yaml"
    path.write_text(yaml.safe_dump({**TINY, **overrides}))
    return path


def _one_step_weights(tmp_path: Path) -> Path:
    """Weights exported (``maskmvs train export``) from a one-step ``maskmvs train run`` of :data:`TINY`."""
    run, w = tmp_path / "run", tmp_path / "w.safetensors"
    cfg_path = _config(tmp_path, masknet_steps=1, dispnet_steps=0, joint_steps=0)
    assert main(["train", "run", "--config", str(cfg_path), "--run-dir", str(run), "--quiet"]) == 0
    assert main(["train", "export", "--run-dir", str(run), "--out", str(w)]) == 0
    return w


def _assert_same_networks(model: torch.nn.Module, source: torch.nn.Module) -> None:
    """Every tensor of ``source``'s state dict is in ``model``'s, equal (``assert_close``, named by key)."""
    for k, v in source.state_dict().items():
        torch.testing.assert_close(model.state_dict()[k], v, msg=k)


def test_loss_options_train_and_the_relative_loss_has_its_own_name(tmp_path: Path) -> None:
    """The two loss options train.

    ``dispnet_loss: relative_l1`` drives every DispNet step (side training, stage 2, joint) and its curve;
    ``masknet_loss: balanced_bce`` trains MaskNet with finite losses.
    """
    run = tmp_path / "run"
    cfg_path = _config(tmp_path, dispnet_loss="relative_l1", masknet_loss="balanced_bce")
    assert main(["train", "run", "--config", str(cfg_path), "--run-dir", str(run), "--quiet"]) == 0
    steps = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    steps = [r for r in steps if "stage" in r and "val_l1_rel" not in r]
    assert {r["stage"] for r in steps} == {"masknet", "dispnet", "joint"}
    assert all("l1_rel_inv" in r and "l1_inv" not in r for r in steps)
    assert all(np.isfinite(r["l1_rel_inv"]) and r["l1_rel_inv"] > 0 for r in steps)
    assert all(np.isfinite(r["bce"]) and r["bce"] > 0 for r in steps if r["stage"] != "dispnet")
    assert main(["train", "plot", "--run-dir", str(run), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 0


def test_dispnet_grad_weight_adds_the_log_gradient_term_and_trains(tmp_path: Path) -> None:
    """``dispnet_grad_weight: w``: DispNet's loss is the L1 plus ``w`` times the gradient term of its finest
    output; a run with it trains to finite losses.
    """
    cfg = load_train_config(_config(tmp_path, dispnet_grad_weight=0.5))
    t = Trainer(cfg, tmp_path / "run", quiet=True)
    depth = torch.rand(2, 1, 32, 48) * 3 + 0.5
    valid = torch.ones_like(depth, dtype=torch.bool)
    preds = [torch.rand(2, 1, 32, 48) + 0.2, torch.rand(2, 1, 16, 24) + 0.2]
    expected = inv_depth_l1(preds, depth, valid) + 0.5 * log_gradient_l1(preds[0], depth, valid)
    assert t._disp_loss(preds, depth, valid).item() == pytest.approx(expected.item(), rel=1e-6)
    assert log_gradient_l1(preds[0], depth, valid).item() > 0.05  # the term is not negligible here
    t.run()
    rows = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert all(np.isfinite(r["l1_inv"]) for r in rows if "l1_inv" in r)


def test_two_stages_checkpoint_resume_and_export(tmp_path: Path) -> None:
    cfg_path = _config(tmp_path)
    run = tmp_path / "run"
    assert main(["train", "run", "--config", str(cfg_path), "--run-dir", str(run), "--quiet"]) == 0
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    stages = {r["stage"] for r in rows if "stage" in r}
    assert stages == {"masknet", "dispnet", "joint"}
    assert any("val_l1_rel" in r for r in rows)
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert state["step"] == 6 and state["opt_mask"]["state"] and state["opt_disp"]["state"]

    out = tmp_path / "w.safetensors"
    assert main(["train", "export", "--run-dir", str(run), "--out", str(out)]) == 0
    cfg, prov = read_weights_metadata(out)
    assert cfg.height == 32 and prov["step"] == 6
    est = DepthEstimator.from_config(EstimatorConfig(method="maskmvs", weights=str(out), device="cpu"))
    assert (est.height, est.width) == (32, 48)
    assert main(["train", "export", "--run-dir", str(run), "--out", str(out)]) == 2  # no clobbering
    png = tmp_path / "curves.png"
    assert main(["train", "plot", "--run-dir", str(run), "--out", str(png)]) == 0
    assert png.stat().st_size > 1000


def test_snapshots_along_the_run_average_into_weights(tmp_path: Path) -> None:
    """``snapshot_every: 2`` of a 6-step run: the weights at steps 2, 4 and 6, the last equal to the export, and
    ``maskmvs train average`` of them loads as an estimator's weights.
    """
    run = tmp_path / "run"
    cfg_path = _config(tmp_path, snapshot_every=2)
    assert main(["train", "run", "--config", str(cfg_path), "--run-dir", str(run), "--quiet"]) == 0
    snaps = sorted((run / "snapshots").glob("*.safetensors"))
    assert [p.name for p in snaps] == [f"step_{k:06d}.safetensors" for k in (2, 4, 6)]
    assert [read_weights_metadata(p)[1]["step"] for p in snaps] == [2, 4, 6]
    out = tmp_path / "final.safetensors"
    assert main(["train", "export", "--run-dir", str(run), "--out", str(out)]) == 0
    last_sd, out_sd = load_weights(snaps[-1]).state_dict(), load_weights(out).state_dict()
    floats = [k for k, v in last_sd.items() if v.is_floating_point()]
    assert floats and all(not torch.equal(last_sd[k].half().float(), last_sd[k]) for k in floats[:1])  # float32
    for k, v in last_sd.items():  # the export is the last snapshot in fp16
        assert torch.equal(v.half().float() if v.is_floating_point() else v, out_sd[k]), k
    first, last = load_weights(snaps[0]).state_dict(), load_weights(snaps[-1]).state_dict()
    assert any(not torch.equal(first[k], last[k]) for k in first)
    swa = tmp_path / "swa.safetensors"
    assert main(["train", "average", *map(str, snaps), "--out", str(swa)]) == 0
    est = DepthEstimator.from_config(EstimatorConfig(method="maskmvs", weights=str(swa), device="cpu"))
    assert (est.height, est.width) == (32, 48)


def test_resume_sets_aside_snapshots_past_the_checkpoint(tmp_path: Path) -> None:
    """A run killed after its step-2 checkpoint and a step-3 snapshot: resumed at step 2, the step-3 file moves
    to ``snapshots/after_step_000002/`` and the resumed run writes its own.
    """
    cfg = load_train_config(_config(tmp_path, masknet_steps=4, dispnet_steps=0, joint_steps=0, snapshot_every=1))
    run = tmp_path / "run"
    part = Trainer(cfg, run, quiet=True)
    for _ in range(2):
        part.train_step()
        part.save_snapshot()
    part.save_checkpoint()
    part.train_step()
    killed = part.save_snapshot()
    assert killed is not None and killed.name == "step_000003.safetensors"
    killed_weights = load_weights(killed).state_dict()
    resumed = Trainer(cfg, run, quiet=True)
    assert resumed.resume() and resumed.step == 2
    aside = run / "snapshots" / "after_step_000002" / "step_000003.safetensors"
    assert aside.is_file() and not killed.exists()
    assert sorted(p.name for p in (run / "snapshots").glob("*.safetensors")) == [
        "step_000001.safetensors",
        "step_000002.safetensors",
    ]
    resumed.run()
    assert sorted(p.name for p in (run / "snapshots").glob("*.safetensors"))[-2:] == [
        "step_000003.safetensors",
        "step_000004.safetensors",
    ]
    moved = load_weights(aside).state_dict()  # moved, not rewritten
    assert all(torch.equal(moved[k], v) for k, v in killed_weights.items())


def test_resume_restores_model_optimiser_step_and_rng(tmp_path: Path) -> None:
    cfg = load_train_config(_config(tmp_path, masknet_steps=4, dispnet_steps=0, joint_steps=0, checkpoint_every=2))
    straight = Trainer(cfg, tmp_path / "a", quiet=True)
    straight.run()
    # Same run, interrupted after the step-2 checkpoint and resumed in a fresh Trainer.
    part = Trainer(cfg, tmp_path / "b", quiet=True)
    part.train_step()
    part.train_step()
    part.save_checkpoint()
    resumed = Trainer(cfg, tmp_path / "b", quiet=True)
    assert resumed.resume() and resumed.step == 2
    resumed.run()
    _assert_same_networks(resumed.model, straight.model)


def test_init_from_weights_uses_a_fresh_optimiser(tmp_path: Path) -> None:
    w = _one_step_weights(tmp_path)
    cfg = load_train_config(_config(tmp_path, masknet_steps=2, dispnet_steps=0, joint_steps=0))
    t = Trainer(cfg, tmp_path / "run2", init_weights=w, quiet=True)
    assert not t.opt_mask.state_dict()["state"]
    assert t.model.config.planes_m == read_weights_metadata(w)[0].planes_m
    t.run()
    assert t.step == 2


def test_init_from_weights_at_another_size_trains_and_exports_that_size(tmp_path: Path) -> None:
    """A fine-tune at 48x64 from 32x48 weights: same networks, and the weights it exports default to 48x64."""
    w = _one_step_weights(tmp_path)
    source = load_weights(w)
    big = {**TINY["model"], "height": 48, "width": 64}  # type: ignore[dict-item]
    cfg = load_train_config(_config(tmp_path, model=big, masknet_steps=1, dispnet_steps=0, joint_steps=0))
    t = Trainer(cfg, tmp_path / "run2", init_weights=w, quiet=True)
    assert (t.model.config.height, t.model.config.width) == (48, 64)
    assert t.model.config.planes_m == source.config.planes_m
    _assert_same_networks(t.model, source)
    t.run()
    out = tmp_path / "w48.safetensors"
    assert main(["train", "export", "--run-dir", str(tmp_path / "run2"), "--out", str(out)]) == 0
    assert (read_weights_metadata(out)[0].height, read_weights_metadata(out)[0].width) == (48, 64)


def test_init_from_weights_takes_the_configs_masknet_padding(tmp_path: Path) -> None:
    """Weights padded to 64 fine-tuned with ``masknet_pad_multiple: 32``: same networks, and the export pads to 32."""
    w = _one_step_weights(tmp_path)
    source = load_weights(w)
    assert source.config.masknet_pad_multiple == 64
    pad32 = {**TINY["model"], "masknet_pad_multiple": 32}  # type: ignore[dict-item]
    cfg = load_train_config(_config(tmp_path, model=pad32, masknet_steps=1, dispnet_steps=0, joint_steps=0))
    t = Trainer(cfg, tmp_path / "run2", init_weights=w, quiet=True)
    assert t.model.config.masknet_pad_multiple == 32 and t.model.masknet.pad_multiple == 32
    _assert_same_networks(t.model, source)
    t.run()
    out = tmp_path / "w32.safetensors"
    assert main(["train", "export", "--run-dir", str(tmp_path / "run2"), "--out", str(out)]) == 0
    assert read_weights_metadata(out)[0].masknet_pad_multiple == 32
    assert load_weights(out).masknet.pad_multiple == 32


def test_init_from_weights_widens_masknet_to_the_configs_cost_channels(tmp_path: Path) -> None:
    """Weights without cost channels fine-tuned with ``masknet_cost: absdiff``: the same masks at the start, then
    cost weights that have moved off zero; weights with cost channels are not narrowed back.
    """
    w = _one_step_weights(tmp_path)
    source = load_weights(w).eval()
    cost = {**TINY["model"], "masknet_cost": "absdiff"}  # type: ignore[dict-item]
    cfg = load_train_config(_config(tmp_path, model=cost, masknet_steps=2, dispnet_steps=0, joint_steps=0))
    t = Trainer(cfg, tmp_path / "run2", init_weights=w, quiet=True)
    assert t.model.config.masknet_cost == "absdiff"
    D = source.config.num_planes
    g = torch.Generator().manual_seed(0)
    ref, warped = torch.randn(1, 3, 32, 48, generator=g), torch.randn(1, 2, D, 3, 32, 48, generator=g)
    with torch.inference_mode():
        torch.testing.assert_close(t.model.eval()(ref, warped)[0], source(ref, warped)[0], atol=1e-6, rtol=0)
    t.model.train()
    t.run()
    out = tmp_path / "wide.safetensors"
    assert main(["train", "export", "--run-dir", str(tmp_path / "run2"), "--out", str(out)]) == 0
    first = load_weights(out).masknet.encoder[0][0][0].weight
    assert read_weights_metadata(out)[0].masknet_cost == "absdiff" and first.shape[1] == 3 * (1 + D) + D
    assert first[:, -D:].abs().max() > 0, "the cost channels trained"
    plain = load_train_config(_config(tmp_path, masknet_steps=1, dispnet_steps=0, joint_steps=0))
    with pytest.raises(ConfigError, match="have 'absdiff' cost channels .* set model.masknet_cost: absdiff"):
        Trainer(plain, tmp_path / "run3", init_weights=out, quiet=True)


def test_init_with_planes_from_config_keeps_networks_and_replaces_planes(tmp_path: Path) -> None:
    w = _one_step_weights(tmp_path)
    source = load_weights(w)
    cfg = load_train_config(
        _config(tmp_path, plane_min_depth_m=1.0, plane_max_depth_m=4.0, masknet_steps=1, dispnet_steps=0, joint_steps=0)
    )
    t = Trainer(cfg, tmp_path / "run2", init_weights=w, quiet=True, planes_from_config=True)
    np.testing.assert_allclose(t.model.config.planes_m, resolve_planes("inverse", 1.0, 4.0, 16))
    assert t.model.config.plane_set == "inverse" and t.model.config.planes_m != source.config.planes_m
    _assert_same_networks(t.model, source)
    assert torch.equal(t.planes_t, torch.as_tensor(t.model.config.planes_m, dtype=torch.float32))


def test_planes_from_config_re_planes_to_log_depth(tmp_path: Path) -> None:
    """``planes: log`` with ``--planes-from-config``: the networks kept, the planes log-uniform and named ``log``."""
    w = _one_step_weights(tmp_path)
    cfg = load_train_config(
        _config(tmp_path, planes="log", plane_min_depth_m=0.5, plane_max_depth_m=10.0, masknet_steps=1, dispnet_steps=0)
    )
    t = Trainer(cfg, tmp_path / "run2", init_weights=w, quiet=True, planes_from_config=True)
    np.testing.assert_allclose(t.model.config.planes_m, np.geomspace(0.5, 10.0, 16), rtol=1e-12)
    assert t.model.config.plane_set == "log"
    _assert_same_networks(t.model, load_weights(w))


def test_planes_from_config_needs_init_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = [
        "train",
        "run",
        "--config",
        str(_config(tmp_path)),
        "--run-dir",
        str(tmp_path / "r"),
        "--planes-from-config",
    ]
    assert main(args) == 2
    assert "--planes-from-config" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ({"neighbours": 3}, "neighbours"),
        ({"flip": 1.5}, "flip"),
        ({"snapshot_every": -1}, "snapshot_every"),
        ({"jitter": -1.0}, "jitter"),
        ({"lr_schedule": "step"}, "lr_schedule"),
        ({"precision": "fp8"}, "precision"),
        ({"dispnet_loss": "l2"}, "dispnet_loss"),
        ({"dispnet_grad_weight": -0.5}, "dispnet_grad_weight"),
        ({"masknet_loss": "focal"}, "masknet_loss"),
        ({"plane_ratio_range": [0.5, 20.0]}, "plane_ratio_range"),
        ({"plane_ratio_range": [30.0, 20.0]}, "plane_ratio_range"),
        ({"plane_centre_range": [2.0, 0.5]}, "plane_centre_range"),
        ({"lr_min_ratio": 1.5}, "lr_min_ratio"),
        ({"scale_range": [1.5, 0.7]}, "scale_range"),
        ({"scale_range": [0.0, 1.0]}, "scale_range"),
        ({"scale_range": [1.0]}, "scale_range"),
        ({"metric_baselines": "yes"}, "metric_baselines"),
        ({"data": [{"kind": "synthetic", "sequences": 1, "scale_range": [2.0, 1.0]}]}, "data[0].scale_range"),
        ({"data": [{"kind": "synthetic", "sequences": 1, "low_texture_fraction": 2.0}]}, "low_texture_fraction"),
        ({"data": [{"kind": "synthetic", "sequences": 1, "motion_blur": -0.1}]}, "motion_blur"),
        ({"data": [{"kind": "synthetic", "sequences": 1, "trajectories": ["spiral"]}]}, "trajectories"),
        ({"data": [{"kind": "synthetic", "sequences": 1, "trajectories": []}]}, "trajectories"),
        ({"data": [{"kind": "kinect", "path": "x"}]}, "data[0].kind"),
        ({"val": [{"kind": "synthetic", "sequences": 1}, {"kind": "kinect", "path": "x"}]}, "val[1].kind"),
        ({"val": [{"kind": "tum"}]}, "val[0].path"),
    ],
)
def test_bad_training_config_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], override: dict, field: str
) -> None:
    bad = _config(tmp_path, **override)
    assert main(["train", "run", "--config", str(bad), "--run-dir", str(tmp_path / "r")]) == 2
    assert field in capsys.readouterr().err


def test_synthetic_source_low_texture_fraction_reaches_the_renderer() -> None:
    def texture(fraction: float) -> float:
        src = DataSource(kind="synthetic", sequences=1, frames_per_sequence=3, seed=7, low_texture_fraction=fraction)
        images = build_stores([src], 48, 64)[0][0].images.astype(float)
        return float(np.abs(np.diff(images, axis=2)).mean())

    assert texture(1.0) < 0.8 * texture(0.0)


def test_synthetic_source_cycles_its_trajectories() -> None:
    src = DataSource(kind="synthetic", sequences=2, frames_per_sequence=3, seed=7, trajectories=["orbit", "rotation"])
    stores = build_stores([src], 32, 40)[0]
    looks_down = [float(-s.poses[0, 2, 2]) for s in stores]  # world z of the optical axis, negated
    travel = [float(np.linalg.norm(s.poses[-1, :3, 3] - s.poses[0, :3, 3])) for s in stores]
    assert looks_down[0] > np.sin(np.radians(15)) and travel[0] > 0.03  # orbit
    assert travel[1] < 0.005  # rotation: the centre barely moves


@pytest.mark.timeout(240)
def test_ddp_with_torchrun_two_gloo_processes(tmp_path: Path) -> None:
    cfg_path = _config(tmp_path, masknet_steps=2, dispnet_steps=1, joint_steps=0, eval_every=100)
    run = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MASTER_ADDR": "127.0.0.1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node=2",
        "--master_addr=127.0.0.1",
        "--master_port=29731",
        "-m",
        "maskmvs_ros",
        "train",
        "run",
        "--config",
        str(cfg_path),
        "--run-dir",
        str(run),
        "--quiet",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=230)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert state["step"] == 3
    assert np.isfinite([float(v.float().sum()) for v in state["model"].values()]).all()


def test_a_source_scale_range_reaches_its_stores() -> None:
    sources = [
        DataSource(kind="synthetic", sequences=1, frames_per_sequence=6, seed=5, scale_range=[1.0, 1.0]),
        DataSource(kind="synthetic", sequences=1, frames_per_sequence=6, seed=6),
    ]
    stores, _ = build_stores([s.validate() for s in sources], 32, 48)
    assert [st.scale_range for st in stores] == [(1.0, 1.0), None]


def test_bf16_steps_follow_fp32_on_identical_batches(tmp_path: Path) -> None:
    """bf16 autocast + channels_last gives the fp32 losses (fp32 weights, Adam and losses).

    The first step (identical weights) within 1 %; later steps within 10 %, as
    Adam steps on a tiny network amplify the rounding differences.
    """
    losses = {}
    for precision in ("fp32", "bf16"):
        cfg = load_train_config(_config(tmp_path, precision=precision, val=[]))
        trainer = Trainer(cfg, tmp_path / precision, quiet=True)
        steps = [trainer.train_step() for _ in range(cfg.masknet_steps + 1)]  # MaskNet stage, then DispNet
        losses[precision] = [[s["bce"] for s in steps[:-1]], [s["l1_inv"] for s in steps]]
        weights = list(trainer.model.parameters())
        assert all(w.dtype == torch.float32 for w in weights)
    conv = trainer.model.masknet.encoder[0][0][0].weight  # the bf16 trainer's
    assert conv.is_contiguous(memory_format=torch.channels_last)
    assert losses["bf16"] != losses["fp32"]  # autocast did run in bf16
    for fp32, bf16 in zip(losses["fp32"], losses["bf16"]):
        np.testing.assert_allclose(bf16[0], fp32[0], rtol=0.01)
        np.testing.assert_allclose(bf16, fp32, rtol=0.1)


@pytest.mark.parametrize(("centre", "planes"), [(None, "inverse"), ([0.5, 2.0], "inverse"), (None, "log")])
def test_plane_ratio_range_sweeps_each_tuple_with_its_own_planes(
    tmp_path: Path, centre: list[float] | None, planes: str
) -> None:
    """Each tuple's planes have the model's spacing (uniform in inverse or in log depth), a drawn range and centre."""
    extra = {} if centre is None else {"plane_centre_range": centre}
    cfg = load_train_config(_config(tmp_path, plane_ratio_range=[3.0, 30.0], val=[], planes=planes, **extra))
    c_lo, c_hi = centre or (0.8, 1.25)
    trainer = Trainer(cfg, tmp_path / "run", quiet=True)
    batch = trainer.sampler.batch(6)
    ref, warped, depth, valid, planes_bd = trainer._volume(batch)
    assert planes_bd.shape == (6, 16) and warped.shape[:3] == (6, 2, 16)
    ratios = (planes_bd[:, -1] / planes_bd[:, 0]).numpy()
    assert np.all((ratios >= 3.0 * 0.999) & (ratios <= 30.0 * 1.001)) and np.ptp(ratios) > 1.0
    uniform = 1.0 / planes_bd.numpy() if planes == "inverse" else np.log(planes_bd.numpy())
    steps = np.diff(uniform, axis=1)
    np.testing.assert_allclose(steps, steps[:, :1].repeat(15, 1), rtol=1e-4)
    for b in range(6):
        centre = float(torch.sqrt(planes_bd[b, 0] * planes_bd[b, -1]))
        median = float(depth[b][valid[b]].median())
        assert c_lo * 0.999 <= centre / median <= c_hi * 1.001
    # each tuple's warp is its own plane sweep
    own, _ = warp_to_planes(batch.src_bn3hw[:1], batch.K_b33[:1], batch.src_T_ref_bn44[:1], planes_bd[0])
    torch.testing.assert_close(warped[:1], own)
    losses = [trainer.train_step() for _ in range(cfg.masknet_steps + 1)]
    assert all(np.isfinite(list(step.values())).all() for step in losses)


class TestPrecisionChoice:
    """``precision`` resolved per device: ``auto`` follows the bf16 units; emulated bf16 warns."""

    def test_auto_follows_the_cpu_bf16_units(self, monkeypatch: pytest.MonkeyPatch) -> None:
        for units, expected in (("amx_bf16", True), (None, False)):
            monkeypatch.setattr(trainer_module, "cpu_bf16_units", lambda units=units: units)
            assert _uses_bf16(TrainPrecision.AUTO, torch.device("cpu")) is expected

    def test_explicit_bf16_without_units_is_kept_with_a_warning(self, monkeypatch: pytest.MonkeyPatch) -> None:
        monkeypatch.setattr(trainer_module, "cpu_bf16_units", lambda: None)
        with pytest.warns(RuntimeWarning, match="without bf16 units .* is emulated"):
            assert _uses_bf16(TrainPrecision.BF16, torch.device("cpu")) is True
        assert _uses_bf16(TrainPrecision.FP32, torch.device("cpu")) is False

    def test_explicit_bf16_with_units_is_quiet(self, monkeypatch: pytest.MonkeyPatch) -> None:
        monkeypatch.setattr(trainer_module, "cpu_bf16_units", lambda: "amx_bf16")
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert _uses_bf16(TrainPrecision.BF16, torch.device("cpu")) is True


def test_a_synthetic_source_s_room_scale_reaches_the_rendered_rooms() -> None:
    """``room_scale`` on a data source renders its rooms with farther walls; a bad factor names the field."""
    src = DataSource(kind="synthetic", sequences=1, frames_per_sequence=3, seed=1003)
    (plain,), _ = trainer_module.build_stores([src], 48, 64)
    (far,), _ = trainer_module.build_stores([dataclasses.replace(src, room_scale=1.6)], 48, 64)
    assert np.median(far.depths) > np.median(plain.depths) and far.depths.max() > plain.depths.max()
    with pytest.raises(ConfigError, match="room_scale"):
        dataclasses.replace(src, room_scale=0.5).validate("data[1]")
    with pytest.raises(ConfigError, match=r"data\[0\]\.room_scale: only for synthetic sources, got 1\.4"):
        DataSource(kind="tum", path="../shared/data/tum", room_scale=1.4).validate("data[0]")
