"""Weight averages ("model soups") of exported weights files that share one model config."""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Sequence
from pathlib import Path

import torch

from maskmvs_ros.core.model import MaskMVSModel, load_weights, read_weights_metadata, save_weights, with_masknet_cost
from maskmvs_ros.errors import WeightsError

__all__ = ["average_weights"]


def average_weights(
    inputs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], overwrite: bool = False
) -> Path:
    """Write the tensor-by-tensor mean of ``inputs`` (at least two weights files) to ``out``, atomically.

    Every floating-point tensor is averaged in float64, BatchNorm's running
    statistics included; integer tensors (BatchNorm's batch counters) are
    taken from the first file. The inputs must have identical model configs
    (planes, widths, resolution, ...): averaging makes sense only for
    fine-tunes of one initialisation. The one exception: a file without
    MaskNet cost channels (``masknet_cost: none``) joins files with them
    widened, its cost weights zero (:func:`~maskmvs_ros.core.model.with_masknet_cost`).
    The output's provenance lists each input (its path as given) with its
    SHA-256 and its own provenance.

    Raises:
        WeightsError: fewer than two inputs, an unreadable input, configs that
            differ from the first file's (the first with cost channels, if any; the message names the
            file and the field), ``out`` is a
            directory, or ``out`` exists without ``overwrite``.
    """
    paths = [Path(p) for p in inputs]
    if len(paths) < 2:
        raise WeightsError(f"weights to average: need at least 2 files, got {len(paths)}")
    metadata = [read_weights_metadata(p) for p in paths]
    configs = [cfg for cfg, _ in metadata]
    # Files without MaskNet cost channels join one with them widened (zero cost weights, the same masks).
    first_cfg = next((c for c in configs if c.masknet_cost != "none"), configs[0])
    states, parts = [], []
    for p, (cfg, prov) in zip(paths, metadata):
        own = dataclasses.replace(first_cfg, masknet_cost=cfg.masknet_cost) if cfg.masknet_cost == "none" else first_cfg
        model = load_weights(p, own)  # refuses a file of another config
        states.append(with_masknet_cost(model, first_cfg.masknet_cost).state_dict())
        parts.append({"path": str(p), "sha256": hashlib.sha256(p.read_bytes()).hexdigest(), "provenance": prov})
    mean = {
        key: torch.stack([s[key].double() for s in states]).mean(dim=0).to(tensor.dtype)
        if tensor.is_floating_point()
        else tensor
        for key, tensor in states[0].items()
    }
    model = MaskMVSModel(first_cfg)
    model.load_state_dict(mean)
    provenance = {"average_of": parts, "config": dataclasses.asdict(first_cfg)}
    return save_weights(out, model, provenance=provenance, overwrite=overwrite)
