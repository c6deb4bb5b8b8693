"""Training recipes (config/training/: the shipped lineage; experiments/) load, validate and fit the shipped model."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from maskmvs_ros.core.model import default_weights_path, read_weights_metadata
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.training.train_config import (
    DataSource,
    DispNetLoss,
    LRSchedule,
    MaskNetLoss,
    SourceKind,
    TrainConfig,
    TrainPrecision,
    load_train_config,
)

REPO = Path(__file__).resolve().parents[2]
LINEAGE = sorted((REPO / "config" / "training").glob("train_*.yaml"))
EXPERIMENTS = sorted((REPO / "experiments").glob("train_*.yaml"))


def test_config_holds_the_shipped_lineage_and_nothing_else() -> None:
    """docs/training.md's steps 1-11: nine recipes, then the four seeds of step 11 (session 20)."""
    assert len(LINEAGE) == 13 and not list((REPO / "config").glob("train_*.yaml"))
    step_11 = [p.name for p in LINEAGE if "room_scale" in p.name]
    assert step_11 == [f"train_w025_ft{n}_room_scale_seed{n}.yaml" for n in (83, 84, 86, 87)]


@pytest.mark.parametrize("doc", ["docs/training.md", "experiments/README.md", "README.md"])
def test_every_recipe_a_document_names_exists(doc: str) -> None:
    text = (REPO / doc).read_text()
    named = set(re.findall(r"(?:config/training|experiments)/train_[A-Za-z0-9_]+\.yaml", text))
    missing = sorted(n for n in named if not (REPO / n).is_file())
    assert not missing, f"{doc} names recipes that are not there: {missing}"


def test_every_experiment_is_in_the_index() -> None:
    index = (REPO / "experiments" / "README.md").read_text()
    assert [p.name for p in EXPERIMENTS if p.name not in index] == []


@pytest.mark.parametrize("path", LINEAGE + EXPERIMENTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_training_recipe_is_valid(path: Path) -> None:
    cfg = load_train_config(path)
    assert cfg.total_steps > 0 and cfg.val
    shipped, _ = read_weights_metadata(default_weights_path())
    # Every recipe trains (or fine-tunes) the shipped networks' widths, at the shipped size or another profile's.
    for key in ("masknet_width", "dispnet_width"):
        assert getattr(cfg.model, key) == getattr(shipped, key), key
    assert (cfg.model.height, cfg.model.width) in {(shipped.height, shipped.width), (240, 320)}
    for src in cfg.data + cfg.val:
        assert src.kind is SourceKind.SYNTHETIC or src.path.startswith("../shared/data/"), src.path


def test_a_recipe_s_choices_load_as_enums(tmp_path: Path) -> None:
    """The YAML's strings become enum members, in the sources too, even for sources built in code."""
    path = tmp_path / "r.yaml"
    path.write_text(
        "lr_schedule: cosine\nprecision: bf16\nmasknet_loss: balanced_bce\ndispnet_loss: relative_l1\n"
        "data:\n  - {kind: synthetic, sequences: 1}\nval:\n  - {kind: tum, path: ../shared/data/tum}\n"
    )
    cfg = load_train_config(path)
    assert cfg.lr_schedule is LRSchedule.COSINE and cfg.precision is TrainPrecision.BF16
    assert cfg.masknet_loss is MaskNetLoss.BALANCED_BCE and cfg.dispnet_loss is DispNetLoss.RELATIVE_L1
    assert [s.kind for s in cfg.data + cfg.val] == [SourceKind.SYNTHETIC, SourceKind.TUM]
    built = TrainConfig(data=[DataSource(kind="synthetic", sequences=1)]).validate()  # a str, as from code
    assert built.data[0].kind is SourceKind.SYNTHETIC
    assert built.dispnet_loss.log_key != cfg.dispnet_loss.log_key  # the two losses log under their own names
    # Strings given in code or through dataclasses.replace are enums at once, before any validate().
    flat = TrainConfig(lr_schedule="constant", masknet_steps=100)
    assert flat.lr_schedule is LRSchedule.CONSTANT and flat.lr_at(99) == flat.lr_masknet
    assert dataclasses.replace(flat, precision="bf16").precision is TrainPrecision.BF16
    with pytest.raises(ConfigError, match="lr_schedule: expected one of constant, cosine, got 'step'"):
        dataclasses.replace(flat, lr_schedule="step")


def test_cosine_schedule_decays_within_each_stage() -> None:
    data = [DataSource(kind="synthetic", sequences=1)]
    cfg = TrainConfig(
        data=data, masknet_steps=11, dispnet_steps=5, joint_steps=0, lr_schedule="cosine", lr_min_ratio=0.1
    ).validate()
    assert cfg.lr_at(0) == pytest.approx(cfg.lr_masknet)
    assert cfg.lr_at(5) == pytest.approx(cfg.lr_masknet * 0.55)  # half way: mean of the two ends
    assert cfg.lr_at(10) == pytest.approx(cfg.lr_masknet * 0.1)
    assert cfg.lr_at(11) == pytest.approx(cfg.lr_dispnet)  # the next stage starts at its own rate
    assert cfg.lr_at(15) == pytest.approx(cfg.lr_dispnet * 0.1)
    rates = [cfg.lr_at(s) for s in range(11)]
    assert all(a > b for a, b in zip(rates, rates[1:]))
    flat = TrainConfig(data=data, masknet_steps=2000, lr_schedule="constant").validate()
    assert {flat.lr_at(s) for s in (0, 500, 1999)} == {flat.lr_masknet}
