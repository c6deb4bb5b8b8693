"""The MaskMVS model (MaskNet + DispNet) and its safetensors weights files.

Weights files hold the two networks' tensors under ``masknet.`` and
``dispnet.`` and, in the safetensors metadata, ``maskmvs_format`` and
``maskmvs_config`` (the :class:`~maskmvs_ros.core.estimator_config.ModelConfig` as JSON) plus
free-form training provenance. Nothing is unpickled.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path

import torch
import torch.nn as nn
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from maskmvs_ros.atomic import atomic_output
from maskmvs_ros.core.estimator_config import ModelConfig, from_dict
from maskmvs_ros.core.networks import DispNet, MaskNet
from maskmvs_ros.core.networks.masknet import widen_first_conv
from maskmvs_ros.errors import ConfigError, WeightsError

__all__ = [
    "MaskMVSModel",
    "neighbour_averaged_masks",
    "with_masknet_cost",
    "save_weights",
    "load_weights",
    "read_weights_metadata",
    "default_weights_path",
    "FORMAT",
]

FORMAT = "maskmvs_ros/1"


class MaskMVSModel(nn.Module):
    """MaskNet and DispNet with their shared :class:`ModelConfig`.

    ``forward(ref_b3hw, warped_bnd3hw, valid_bndhw=None)`` runs MaskNet once
    per neighbour (batched), averages the finest masks over neighbours
    (paper Sec. 3.2) and feeds them with the reference to DispNet. Returns
    ``(masks, inv_depth)``; in training mode each is a list over scales, and
    the masks list holds the neighbour-averaged masks.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config.validate()
        D = config.num_planes
        self.masknet = MaskNet(D, config.masknet_width, config.masknet_pad_multiple, config.masknet_cost)
        self.dispnet = DispNet(D, config.dispnet_width)

    def masks(self, ref_b3hw: torch.Tensor, warped_bnd3hw: torch.Tensor) -> torch.Tensor | list[torch.Tensor]:
        """Neighbour-averaged masks (B, D, H, W), or a list over scales in training."""
        return neighbour_averaged_masks(self.masknet, ref_b3hw, warped_bnd3hw)

    def forward(
        self, ref_b3hw: torch.Tensor, warped_bnd3hw: torch.Tensor
    ) -> tuple[torch.Tensor | list[torch.Tensor], torch.Tensor | list[torch.Tensor]]:
        """Masks and inverse depth (1/m); see the class docstring."""
        masks = self.masks(ref_b3hw, warped_bnd3hw)
        finest = masks if isinstance(masks, torch.Tensor) else masks[0]
        inv = self.dispnet(ref_b3hw, finest)
        return masks, inv


def neighbour_averaged_masks(
    masknet: nn.Module, ref_b3hw: torch.Tensor, warped_bnd3hw: torch.Tensor
) -> torch.Tensor | list[torch.Tensor]:
    """Run ``masknet`` once per neighbour (batched) and average the masks (paper Sec. 3.2).

    ``masknet`` may be a wrapped MaskNet (e.g. DistributedDataParallel).
    Returns (B, D, H, W), or a list over scales when it returns one (training).
    """
    B, N, D, C, H, W = warped_bnd3hw.shape
    ref = ref_b3hw.unsqueeze(1).expand(B, N, C, H, W).reshape(B * N, C, H, W)
    out = masknet(ref, warped_bnd3hw.reshape(B * N, D, C, H, W))
    if isinstance(out, torch.Tensor):
        return out.reshape(B, N, D, H, W).mean(dim=1)
    return [m.reshape(B, N, D, *m.shape[-2:]).mean(dim=1) for m in out]


def with_masknet_cost(model: MaskMVSModel, cost: str) -> MaskMVSModel:
    """``model`` widened to MaskNet cost channels ``cost``: a new model whose cost weights start at zero.

    ``model`` itself where it has them already. The new model is on
    ``model``'s device and in its mode, and gives the same masks and depth
    (in eval mode; in training mode BatchNorm's batch statistics follow the
    same inputs too). Only a model without cost channels (``masknet_cost: none``)
    can be widened.

    Raises:
        WeightsError: ``model`` already has cost channels of another kind.
    """
    have = model.config.masknet_cost
    if have == cost:
        return model
    if have != "none":
        raise WeightsError(f"masknet_cost: weights with {have!r} cost channels cannot become {cost!r}")
    wide = MaskMVSModel(dataclasses.replace(model.config, masknet_cost=cost))
    wide.masknet.load_state_dict(widen_first_conv(model.masknet.state_dict(), wide.masknet.in_channels))
    wide.dispnet.load_state_dict(model.dispnet.state_dict())
    return wide.to(next(model.parameters()).device).train(model.training)


def default_weights_path() -> Path:
    """The shipped default weights file (may not exist in a source checkout)."""
    return Path(__file__).resolve().parents[1] / "weights" / "maskmvs_w025.safetensors"


def save_weights(
    path: str | os.PathLike[str],
    model: MaskMVSModel,
    provenance: Mapping[str, object] | None = None,
    half: bool = True,
    overwrite: bool = False,
) -> Path:
    """Write ``model`` to a safetensors file atomically (fp16 tensors if ``half``)."""
    p = Path(path)
    if p.is_dir():
        raise WeightsError(f"weights output {str(p)!r} is a directory; name a .safetensors file")
    if p.exists() and not overwrite:
        raise WeightsError(f"weights output {str(p)!r} exists; pass --overwrite to replace it")
    tensors = {}
    for k, v in model.state_dict().items():
        v = v.detach().cpu().contiguous()
        if half and v.is_floating_point():
            v = v.half()
        tensors[k] = v
    meta = {
        "maskmvs_format": FORMAT,
        "maskmvs_config": json.dumps(dataclasses.asdict(model.config)),
        "maskmvs_provenance": json.dumps(dict(provenance or {}), default=str),
    }
    with atomic_output(p) as tmp:
        save_file(tensors, str(tmp), metadata=meta)
    return p


def read_weights_metadata(path: str | os.PathLike[str]) -> tuple[ModelConfig, dict[str, object]]:
    """Model config and provenance from a weights file's metadata."""
    p = Path(path)
    if not p.is_file():
        raise WeightsError(f"weights: file {str(p)!r} does not exist")
    try:
        with safe_open(str(p), framework="pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError) as err:
        raise WeightsError(f"weights {str(p)!r}: not a readable safetensors file: {err}") from err
    if meta.get("maskmvs_format") != FORMAT:
        raise WeightsError(f"weights {str(p)!r}: maskmvs_format is {meta.get('maskmvs_format')!r}, expected {FORMAT!r}")
    try:
        raw = json.loads(meta["maskmvs_config"])
        if not isinstance(raw, dict):
            raise ConfigError(f"maskmvs_config: expected a JSON object, got {type(raw).__name__}")
        cfg = from_dict(ModelConfig, raw, "maskmvs_config")
        prov = json.loads(meta.get("maskmvs_provenance", "{}"))
    except (KeyError, json.JSONDecodeError, ConfigError, TypeError) as err:
        raise WeightsError(f"weights {str(p)!r}: bad maskmvs_config metadata: {err}") from err
    return cfg, prov


def load_weights(path: str | os.PathLike[str], config: ModelConfig | None = None) -> MaskMVSModel:
    """Build the model from a weights file (config from its metadata).

    If ``config`` is given it must agree with the file's config, and every
    tensor must fit; otherwise :class:`WeightsError` names the mismatch.
    """
    file_cfg, _ = read_weights_metadata(path)
    if config is not None and dataclasses.asdict(config) != dataclasses.asdict(file_cfg):
        diff = [
            f"{k}: file {v!r} vs requested {getattr(config, k)!r}"
            for k, v in dataclasses.asdict(file_cfg).items()
            if getattr(config, k) != v
        ]
        raise WeightsError(f"weights {str(path)!r} do not fit the model config ({'; '.join(diff)})")
    model = MaskMVSModel(file_cfg)
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError) as err:
        raise WeightsError(f"weights {str(path)!r}: cannot read tensors: {err}") from err
    own = model.state_dict()
    missing = sorted(set(own) - set(tensors))
    extra = sorted(set(tensors) - set(own))
    bad = [k for k in own if k in tensors and tensors[k].shape != own[k].shape]
    if missing or extra or bad:
        detail = (
            f"missing {missing[:3]}"
            if missing
            else f"unexpected {extra[:3]}"
            if extra
            else f"shape of {bad[0]}: file {tuple(tensors[bad[0]].shape)} vs model {tuple(own[bad[0]].shape)}"
        )
        raise WeightsError(f"weights {str(path)!r} do not fit the model config: {detail}")
    model.load_state_dict({k: v.to(own[k].dtype) for k, v in tensors.items()})
    return model
