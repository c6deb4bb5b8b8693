"""The training configs shipped in config/ load, validate and match the shipped weights' model."""

from __future__ import annotations

from pathlib import Path

import pytest

from maskmvs_ros.core.model import default_weights_path, read_weights_metadata
from maskmvs_ros.training.train_config import load_train_config

REPO = Path(__file__).resolve().parents[2]
CONFIGS = sorted((REPO / "config").glob("train_*.yaml"))


def test_there_are_shipped_training_configs() -> None:
    assert len(CONFIGS) >= 4


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_training_config_is_valid(path: Path) -> None:
    cfg = load_train_config(path)
    assert cfg.total_steps > 0 and cfg.val
    shipped, _ = read_weights_metadata(default_weights_path())
    # Every shipped recipe trains (or fine-tunes) the shipped model size.
    for key in ("masknet_width", "dispnet_width", "height", "width"):
        assert getattr(cfg.model, key) == getattr(shipped, key), key
    for src in cfg.data + cfg.val:
        assert src.kind == "synthetic" or src.path.startswith("../shared/data/"), src.path


def test_cosine_schedule_decays_within_each_stage() -> None:
    cfg = load_train_config(
        REPO / "config" / "train_w025_ft4_scale.yaml",
        {"masknet_steps": 11, "dispnet_steps": 5, "joint_steps": 0, "lr_min_ratio": 0.1},
    )
    assert cfg.lr_schedule == "cosine"
    assert cfg.lr_at(0) == pytest.approx(cfg.lr_masknet)
    assert cfg.lr_at(5) == pytest.approx(cfg.lr_masknet * 0.55)  # half way: mean of the two ends
    assert cfg.lr_at(10) == pytest.approx(cfg.lr_masknet * 0.1)
    assert cfg.lr_at(11) == pytest.approx(cfg.lr_dispnet)  # the next stage starts at its own rate
    assert cfg.lr_at(15) == pytest.approx(cfg.lr_dispnet * 0.1)
    rates = [cfg.lr_at(s) for s in range(11)]
    assert all(a > b for a, b in zip(rates, rates[1:]))
    flat = load_train_config(REPO / "config" / "train_w025_ft4_scale.yaml", {"lr_schedule": "constant"})
    assert {flat.lr_at(s) for s in (0, 500, 1999)} == {flat.lr_masknet}
