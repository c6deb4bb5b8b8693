"""The training configs shipped in config/ load, validate and match the shipped weights' model."""

from __future__ import annotations

from pathlib import Path

import pytest

from maskmvs_ros.model import default_weights_path, read_weights_metadata
from maskmvs_ros.training.config import load_train_config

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
