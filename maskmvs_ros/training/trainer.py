"""The training loop: stage 1 MaskNet (BCE), stage 2 DispNet (multi-scale L1), optional joint.

Checkpoints (model, both Adam states, step, RNG states) go to
``<run_dir>/checkpoint.pt`` every ``checkpoint_every`` steps, written
atomically and loaded with ``torch.load(weights_only=True)``; with
``snapshot_every`` the weights alone also go to
``<run_dir>/snapshots/step_NNNNNN.safetensors``, for weight averages along
the run. Logs are JSONL
(``<run_dir>/log.jsonl``). Under ``torchrun`` (``WORLD_SIZE > 1``) both
networks are wrapped in DistributedDataParallel (gloo on CPU, nccl on CUDA)
and each rank draws its own tuples.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from maskmvs_ros.data.datasets.common import FrameSequence

if TYPE_CHECKING:
    from maskmvs_ros.data.synthetic.scene import DepthProfile
    from maskmvs_ros.data.synthetic.trajectories import TrajectoryKind

import contextlib
import json
import os
import random
import time
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel as DDP
from tqdm import tqdm

from maskmvs_ros.core.estimator_config import ModelConfig, resolve_planes
from maskmvs_ros.core.geometry.warp import warp_to_planes
from maskmvs_ros.core.metrics import average_metrics, compute_metrics
from maskmvs_ros.core.model import (
    MaskMVSModel,
    load_weights,
    neighbour_averaged_masks,
    save_weights,
    with_masknet_cost,
)
from maskmvs_ros.core.plane_units import reference_to_inverse_depth
from maskmvs_ros.core.planes import DepthHistogram, histogram_planes, spacing_of
from maskmvs_ros.core.precision import cpu_bf16_units
from maskmvs_ros.data.datasets.common import parse_frame_slice
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.training.losses import inv_depth_l1, log_gradient_l1, mask_bce
from maskmvs_ros.training.samples import Batch, FrameStore, TupleSampler
from maskmvs_ros.training.train_config import (
    DataSource,
    DispNetLoss,
    MaskNetLoss,
    SourceKind,
    TrainConfig,
    TrainPrecision,
)

__all__ = ["Trainer", "build_stores", "repo_path"]


def repo_path(path: str) -> Path:
    """Resolve a data path; relative paths are taken from the repository/CWD."""
    return Path(path).expanduser()


def _source_frames(src: DataSource, height: int, width: int) -> list[FrameStore]:
    size = (height, width)
    if src.kind is not SourceKind.SYNTHETIC:
        from maskmvs_ros.data.datasets import load_generic, load_sevenscenes, load_tum

        loaders: dict[SourceKind, Callable[..., FrameSequence]] = {
            SourceKind.SEVENSCENES: load_sevenscenes,
            SourceKind.TUM: load_tum,
            SourceKind.GENERIC: load_generic,
        }
        load = loaders[src.kind]
        frames = load(repo_path(src.path), frames=parse_frame_slice(src.frames), size=size)
        return [FrameStore(frames, height, width, f"{src.kind.value}:{src.path}")]
    from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence

    stores = []
    for k in range(src.sequences):
        cfg = SyntheticConfig(
            width=width,
            height=height,
            focal_px=0.9 * width,
            frames=src.frames_per_sequence,
            profile=cast("DepthProfile", src.profile),  # a str: SyntheticConfig converts it
            trajectory=cast("TrajectoryKind", src.trajectories[k % len(src.trajectories)]),
            seed=src.seed + k,
            low_texture_fraction=src.low_texture_fraction,
            motion_blur=src.motion_blur,
            texture_photos=tuple(src.texture_photos),
            photo_fraction=src.photo_fraction,
            room_scale=src.room_scale,
        )
        stores.append(FrameStore(generate_sequence(cfg), height, width, f"synthetic:{src.seed + k}"))
    return stores


def build_stores(sources: list[DataSource], height: int, width: int) -> tuple[list[FrameStore], list[float]]:
    """Load every source (validated first: :class:`ConfigError` names a bad field) into frame stores.

    Returns the stores and their sampling weights.
    """
    stores, weights = [], []
    for src in sources:
        group = _source_frames(src.validate(), height, width)
        for store in group:
            store.scale_range = cast(tuple[float, float], tuple(src.scale_range)) if src.scale_range else None
        stores += group
        weights += [src.weight / len(group)] * len(group)
    return stores, weights


def _uses_bf16(precision: TrainPrecision, device: torch.device) -> bool:
    """Whether the forward passes run in bf16 autocast: ``precision`` resolved for ``device``.

    ``auto`` picks bf16 on a CPU with bf16 units or a GPU with bf16. An explicit
    ``bf16`` on a CPU without the units is kept, with a warning: it is emulated there.
    """
    cuda = device.type == "cuda"
    fast = torch.cuda.is_bf16_supported(including_emulation=False) if cuda else cpu_bf16_units() is not None
    if precision is TrainPrecision.AUTO:
        return fast
    if precision is TrainPrecision.BF16 and not fast:
        units = "a GPU without native bf16" if cuda else "a CPU without bf16 units (AMX / AVX512-BF16)"
        warnings.warn(
            f"precision: bf16 on {device}, {units}, is emulated: much slower than fp32 (an AVX2-only AMD EPYC: "
            "29 s against 2.9 s a step); precision: auto picks fp32 there",
            RuntimeWarning,
            stacklevel=3,
        )
    return precision is TrainPrecision.BF16


def _rng_state(rng: np.random.Generator) -> dict[str, Any]:
    return {
        "torch": torch.get_rng_state(),
        "python": list(random.getstate()[1]),
        "numpy": json.dumps(rng.bit_generator.state),
    }


class Trainer:
    """Runs a :class:`TrainConfig` in ``run_dir``, resumable."""

    def __init__(
        self,
        config: TrainConfig,
        run_dir: Path,
        init_weights: Path | None = None,
        quiet: bool = False,
        planes_from_config: bool = False,
    ) -> None:
        """Build data and model; ``init_weights`` starts from a weights file (fresh optimisers).

        With ``planes_from_config`` the network weights are kept but the planes
        come from the config (to fine-tune onto another plane set). The
        weights' network size (``height``, ``width``: the resolution a
        replay or the node runs at by default) is the config's ``model`` size,
        the size the training data is rendered at.
        """
        self.cfg = config.validate()
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.quiet = quiet
        self.distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
        if self.distributed and not dist.is_initialized():
            dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        self.rank = dist.get_rank() if self.distributed else 0
        self.device = torch.device(
            f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu"
        )
        self.bf16 = _uses_bf16(config.precision, self.device)
        if config.threads:
            torch.set_num_threads(config.threads)
        torch.manual_seed(config.seed)  # identical initial weights on every rank
        random.seed(config.seed + self.rank)
        m = config.model
        stores, weights = build_stores(config.data, m.height, m.width)
        if init_weights is not None:
            self.model = load_weights(init_weights)
            if planes_from_config:
                planes = [float(x) for x in self._planes(stores)]
                if len(planes) != len(self.model.config.planes_m):
                    raise ConfigError(
                        f"model.num_planes: the config gives {len(planes)} planes, the weights "
                        f"{init_weights} have {len(self.model.config.planes_m)}"
                    )
                self.model = self._with_config(planes_m=planes, plane_set=config.planes)
            if (self.model.config.height, self.model.config.width) != (m.height, m.width):
                # The data is rendered at the config's size, so the weights' network size follows it.
                self.model = self._with_config(height=m.height, width=m.width)
            if self.model.config.masknet_pad_multiple != m.masknet_pad_multiple:
                # The same networks on less (or more) padding: the config's model says which it trains.
                self.model = self._with_config(masknet_pad_multiple=m.masknet_pad_multiple)
            if self.model.config.masknet_cost != m.masknet_cost:
                if self.model.config.masknet_cost != "none":
                    have = self.model.config.masknet_cost
                    raise ConfigError(
                        f"model.masknet_cost: the weights {init_weights} have {have!r} cost channels and the config "
                        f"asks for {m.masknet_cost!r}; set model.masknet_cost: {have} (weights cannot be narrowed; "
                        "only weights without cost channels, 'none', are widened)"
                    )
                self.model = with_masknet_cost(self.model, m.masknet_cost)
        else:
            planes_m = self._planes(stores)
            mc = ModelConfig(**{**asdict(m), "planes_m": [float(x) for x in planes_m], "plane_set": config.planes})
            self.model = MaskMVSModel(mc)
        self._install(self.model)
        median = float(np.nanmedian(np.concatenate([s.depths[::4].ravel() for s in stores])))
        self.sampler = TupleSampler(
            stores,
            weights,
            config.neighbours,
            median_depth_m=median,
            jitter=config.jitter,
            flip=config.flip,
            scale_range=cast(tuple[float, float], tuple(config.scale_range)),
            seed=config.seed + 1000 * self.rank,
            metric_baselines=config.metric_baselines,
        )
        self.val = None
        if config.val:
            vstores, vweights = build_stores(config.val, m.height, m.width)
            vs = TupleSampler(vstores, vweights, config.neighbours, median_depth_m=median, jitter=0.0, seed=12345)
            self.val = [vs.batch(1) for _ in range(config.val_tuples)]
        self.step = 0
        self.ckpt = self.run_dir / "checkpoint.pt"
        self.log_path = self.run_dir / "log.jsonl"

    def _with_config(self, **changes: object) -> MaskMVSModel:
        """The current networks in a model whose config has ``changes`` (planes, network size)."""
        model = MaskMVSModel(ModelConfig(**{**asdict(self.model.config), **changes}))
        model.load_state_dict(self.model.state_dict())
        return model

    def _install(self, model: MaskMVSModel) -> None:
        """Make ``model`` the trained model: device, planes, DDP wrappers, fresh Adam optimisers."""
        c = self.cfg
        self.model = model.to(self.device)
        if self.bf16:
            self.model = self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.planes_t = torch.as_tensor(model.config.planes_m, dtype=torch.float32, device=self.device)
        self.ref_inv_t = 1.0 / self.planes_t
        self.plane_rng = np.random.default_rng(c.seed + 7 + 1000 * self.rank)
        self.masknet = DDP(model.masknet) if self.distributed else model.masknet
        self.dispnet = DDP(model.dispnet) if self.distributed else model.dispnet
        self.opt_mask = torch.optim.Adam(model.masknet.parameters(), lr=c.lr_masknet, betas=(0.9, 0.999))
        self.opt_disp = torch.optim.Adam(model.dispnet.parameters(), lr=c.lr_dispnet, betas=(0.9, 0.999))
        self.opt_joint: torch.optim.Optimizer | None = None

    def _planes(self, stores: list[FrameStore]) -> np.ndarray:
        c = self.cfg
        D = c.model.num_planes
        if c.planes == "histogram":
            hist = DepthHistogram(d_max=max(float(np.nanmax(s.depths)) for s in stores) * 1.001, bins=200)
            for s in stores:
                hist.add(s.depths)
            return histogram_planes(hist, D, c.theta_min, c.theta_max)
        return resolve_planes(c.planes, c.plane_min_depth_m, c.plane_max_depth_m, D)

    # -- checkpoints -------------------------------------------------------------------------
    def save_checkpoint(self) -> None:
        """Write the full training state atomically (rank 0 only)."""
        if self.rank != 0:
            return
        state = {
            "step": self.step,
            "model": self.model.state_dict(),
            "model_config": json.dumps(asdict(self.model.config)),
            "opt_mask": self.opt_mask.state_dict(),
            "opt_disp": self.opt_disp.state_dict(),
            "opt_joint": self.opt_joint.state_dict() if self.opt_joint else {},
            "rng": _rng_state(self.sampler.rng),
        }
        tmp = self.ckpt.with_suffix(".pt.partial")
        torch.save(state, tmp)
        os.replace(tmp, self.ckpt)

    def save_snapshot(self) -> Path | None:
        """Write the float32 weights at this step to ``<run_dir>/snapshots/step_NNNNNN.safetensors`` (rank 0 only)."""
        if self.rank != 0:
            return None
        path = self.run_dir / "snapshots" / f"step_{self.step:06d}.safetensors"
        path.parent.mkdir(exist_ok=True)
        prov = {"step": self.step, "run_dir": str(self.run_dir), "config": asdict(self.model.config)}
        return save_weights(path, self.model, provenance=prov, half=False, overwrite=True)

    def resume(self) -> bool:
        """Load ``checkpoint.pt`` if present; return whether it was loaded."""
        if not self.ckpt.is_file():
            return False
        state = torch.load(self.ckpt, map_location=self.device, weights_only=True)
        cfg = ModelConfig(**json.loads(state["model_config"]))
        if asdict(cfg) != asdict(self.model.config):
            self._install(MaskMVSModel(cfg))
        self.model.load_state_dict(state["model"])
        self.opt_mask.load_state_dict(state["opt_mask"])
        self.opt_disp.load_state_dict(state["opt_disp"])
        self.step = int(state["step"])
        if state["opt_joint"]:
            self._make_joint().load_state_dict(state["opt_joint"])
        rng = state["rng"]
        torch.set_rng_state(rng["torch"])
        random.setstate((3, tuple(rng["python"]), None))
        self.sampler.rng.bit_generator.state = json.loads(rng["numpy"])
        self._set_aside_later_snapshots()
        return True

    def _set_aside_later_snapshots(self) -> None:
        """Move snapshots past the resumed step to ``snapshots/after_step_NNNNNN/``.

        The resumed run writes its own, so an average of ``snapshots/*.safetensors`` never mixes two runs;
        nothing is deleted.
        """
        folder = self.run_dir / "snapshots"
        if self.rank != 0 or not folder.is_dir():
            return
        later = [p for p in folder.glob("step_*.safetensors") if int(p.stem.split("_")[1]) > self.step]
        if later:
            aside = folder / f"after_step_{self.step:06d}"
            aside.mkdir(exist_ok=True)
            for p in later:
                os.replace(p, aside / p.name)

    def _make_joint(self) -> torch.optim.Optimizer:
        if self.opt_joint is None:
            self.opt_joint = torch.optim.Adam(self.model.parameters(), lr=self.cfg.lr_joint, betas=(0.9, 0.999))
        return self.opt_joint

    # -- steps -------------------------------------------------------------------------------
    def _tuple_planes(self, depth_b1hw: torch.Tensor, valid_b1hw: torch.Tensor, random: bool) -> torch.Tensor:
        """(B, D) planes (m): the reference planes, or with ``plane_ratio_range`` a random set per tuple.

        A random set has the model's spacing (uniform in log depth when the
        model's planes are, else uniform in inverse depth) with far / near drawn
        log-uniformly from the range and its geometric centre at the tuple's
        median GT depth times a log-uniform factor from ``plane_centre_range``.
        """
        B, D = depth_b1hw.shape[0], self.planes_t.numel()
        if self.cfg.plane_ratio_range is None or not random:
            return self.planes_t.expand(B, D)
        lo, hi = self.cfg.plane_ratio_range
        spacing = spacing_of(self.model.config.planes_m)
        rows = []
        for b in range(B):
            d = depth_b1hw[b][valid_b1hw[b]]
            median = float(d.median()) if d.numel() else float(np.sqrt(self.planes_t[0] * self.planes_t[-1]))
            ratio = float(np.exp(self.plane_rng.uniform(np.log(lo), np.log(hi))))
            c_lo, c_hi = self.cfg.plane_centre_range
            centre = median * float(np.exp(self.plane_rng.uniform(np.log(c_lo), np.log(c_hi))))
            near, far = centre / np.sqrt(ratio), centre * np.sqrt(ratio)
            rows.append(torch.as_tensor(spacing(near, far, D), dtype=torch.float32))  # nearest first
        return torch.stack(rows).to(self.device)

    def _volume(
        self, b: Batch, random_planes: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reference, warped volume, GT depth, GT validity and the (B, D) planes of each tuple.

        ``random_planes=False`` sweeps the reference planes (validation).
        """
        dev = self.device
        depth = b.depth_b1hw.to(dev)
        mc = self.model.config
        gt_valid = torch.isfinite(depth) & (depth >= mc.min_depth_m) & (depth <= mc.max_depth_m)
        planes_bd = self._tuple_planes(depth, gt_valid, random_planes)
        src, K, T = b.src_bn3hw.to(dev), b.K_b33.to(dev), b.src_T_ref_bn44.to(dev)
        with torch.no_grad():
            if self.cfg.plane_ratio_range is None or not random_planes:
                warped, _ = warp_to_planes(src, K, T, self.planes_t)
            else:
                warped = torch.cat(
                    [
                        warp_to_planes(src[i : i + 1], K[i : i + 1], T[i : i + 1], planes_bd[i])[0]
                        for i in range(src.shape[0])
                    ]
                )
        return b.ref_b3hw.to(dev), warped, depth, gt_valid, planes_bd

    def _autocast(self) -> contextlib.AbstractContextManager[None]:
        """bf16 autocast for the forward passes when ``precision`` resolves to bf16 (losses stay fp32)."""
        if not self.bf16:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def stage(self) -> str:
        """Stage of the current step: ``masknet``, ``dispnet`` or ``joint``."""
        return self.cfg.stage_at(self.step)[0]

    def _masks(self, ref: torch.Tensor, warped: torch.Tensor) -> list[torch.Tensor]:
        with self._autocast():
            out = neighbour_averaged_masks(self.masknet, ref, warped)
        return [m.float() for m in ([out] if isinstance(out, torch.Tensor) else out)]

    def _inv_depth(self, ref: torch.Tensor, masks: torch.Tensor, planes_bd: torch.Tensor) -> list[torch.Tensor]:
        """DispNet's multi-scale output mapped from reference-plane units to inverse depth (1/m)."""
        with self._autocast():
            out = self.dispnet(ref, masks)
        return [reference_to_inverse_depth(p, self.ref_inv_t, 1.0 / planes_bd) for p in out]

    def train_step(self) -> dict[str, float]:
        """One optimisation step of the current stage; returns losses."""
        stage = self.stage()
        ref, warped, depth, valid, planes_bd = self._volume(self.sampler.batch(self.cfg.batch_size))
        opt = {"masknet": self.opt_mask, "dispnet": self.opt_disp}.get(stage) or self._make_joint()
        for group in opt.param_groups:
            group["lr"] = self.cfg.lr_at(self.step)
        out: dict[str, float] = {}
        if stage == "masknet":
            self.model.masknet.train()
            masks = self._masks(ref, warped)
            loss = self._mask_loss(masks, depth, valid, planes_bd)
            self.opt_mask.zero_grad(set_to_none=True)
            loss.backward()
            self.opt_mask.step()
            out["bce"] = float(loss.detach())
            if self.cfg.dispnet_during_masknet:
                out[self._disp_key] = self._disp_step(ref, masks[0].detach(), depth, valid, planes_bd)
        elif stage == "dispnet":
            self.model.masknet.eval()
            with torch.no_grad():
                masks = self._masks(ref, warped)
            out[self._disp_key] = self._disp_step(ref, masks[0], depth, valid, planes_bd)
        else:
            self.model.train()
            masks = self._masks(ref, warped)
            bce = self._mask_loss(masks, depth, valid, planes_bd)
            self.dispnet.train()
            l1 = self._disp_loss(self._inv_depth(ref, masks[0], planes_bd), depth, valid)
            loss = l1 + 0.1 * bce
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            out.update({"bce": float(bce.detach()), self._disp_key: float(l1.detach())})
        self.step += 1
        return out

    @property
    def _disp_key(self) -> str:
        """The log name of this run's DispNet loss (``l1_inv`` for the paper's)."""
        return self.cfg.dispnet_loss.log_key

    def _mask_loss(
        self, masks: list[torch.Tensor], depth: torch.Tensor, valid: torch.Tensor, planes_bd: torch.Tensor
    ) -> torch.Tensor:
        """The configured MaskNet loss (``masknet_loss``) of the multi-scale masks."""
        return mask_bce(masks, depth, valid, planes_bd, balanced=self.cfg.masknet_loss is MaskNetLoss.BALANCED_BCE)

    def _disp_loss(self, preds: list[torch.Tensor], depth: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """The configured DispNet loss of multi-scale inverse-depth predictions (1/m).

        That is ``dispnet_loss``, plus ``dispnet_grad_weight`` times the log-depth gradient term on the finest output;
        the log's DispNet value (``l1_inv`` / ``l1_rel_inv``) is this sum.
        """
        loss = inv_depth_l1(preds, depth, valid, relative=self.cfg.dispnet_loss is DispNetLoss.RELATIVE_L1)
        if self.cfg.dispnet_grad_weight > 0:
            loss = loss + self.cfg.dispnet_grad_weight * log_gradient_l1(preds[0], depth, valid)
        return loss

    def _disp_step(
        self, ref: torch.Tensor, masks: torch.Tensor, depth: torch.Tensor, valid: torch.Tensor, planes_bd: torch.Tensor
    ) -> float:
        self.model.dispnet.train()
        loss = self._disp_loss(self._inv_depth(ref, masks, planes_bd), depth, valid)
        self.opt_disp.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_disp.step()
        return float(loss.detach())

    def evaluate(self) -> dict[str, float]:
        """Metrics of the current model on the fixed validation tuples."""
        if not self.val:
            return {}
        self.model.eval()
        rows = []
        with torch.inference_mode():
            for b in self.val:
                ref, warped, depth, valid, _ = self._volume(b, random_planes=False)
                _, inv = self.model(ref, warped)  # the reference planes: network units are 1/m
                pred = 1.0 / inv[0, 0].clamp_min(1.0 / self.model.config.max_depth_m)
                rows.append(compute_metrics(pred.cpu().numpy(), depth[0, 0].cpu().numpy()))
        return {f"val_{k}": v for k, v in average_metrics(rows).items()}

    def _log(self, record: dict[str, Any]) -> None:
        if self.rank == 0:
            with self.log_path.open("a") as f:
                f.write(json.dumps(record) + "\n")

    def run(self) -> None:
        """Train until ``total_steps``, checkpointing and evaluating on the way."""
        c = self.cfg
        total = c.total_steps
        bar = tqdm(
            total=total, initial=self.step, disable=self.quiet or self.rank != 0, unit="step", dynamic_ncols=True
        )
        t0 = time.time()
        acc: dict[str, list[float]] = {}
        try:
            while self.step < total:
                stage = self.stage()
                losses = self.train_step()
                for k, v in losses.items():
                    acc.setdefault(k, []).append(v)
                bar.update(1)
                bar.set_postfix({"stage": stage, **{k: f"{v:.4f}" for k, v in losses.items()}})
                if self.step % c.log_every == 0:
                    rec = {
                        "step": self.step,
                        "stage": stage,
                        "time_s": round(time.time() - t0, 1),
                        "lr": c.lr_at(self.step - 1),
                    }
                    rec.update({k: float(np.mean(v)) for k, v in acc.items()})
                    acc.clear()
                    self._log(rec)
                if self.step % c.eval_every == 0 or self.step == total:
                    self._log({"step": self.step, "stage": stage, **self.evaluate()})
                if self.step % c.checkpoint_every == 0 or self.step == total:
                    self.save_checkpoint()
                if c.snapshot_every and self.step % c.snapshot_every == 0:
                    self.save_snapshot()
        except KeyboardInterrupt:
            self.save_checkpoint()
            raise
        finally:
            bar.close()
