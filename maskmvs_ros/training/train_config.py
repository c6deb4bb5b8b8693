"""The training config file (YAML, ``yaml.safe_load``) as typed dataclasses."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from maskmvs_ros.data.synthetic.scene import DepthProfile
    from maskmvs_ros.data.synthetic.trajectories import TrajectoryKind

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from maskmvs_ros.core.estimator_config import ModelConfig, from_dict, load_yaml, parse_enum
from maskmvs_ros.data.datasets.common import parse_frame_slice
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig
from maskmvs_ros.errors import ConfigError, DataError

__all__ = [
    "DataSource",
    "DispNetLoss",
    "LRSchedule",
    "MaskNetLoss",
    "SourceKind",
    "TrainConfig",
    "TrainPrecision",
    "load_train_config",
]


def _check_scale_range(value: list[float], name: str) -> None:
    if len(value) != 2 or not 0.0 < value[0] <= value[1]:
        raise ConfigError(f"{name}: expected [lo, hi] with 0 < lo <= hi, got {value}")


class SourceKind(str, enum.Enum):
    """Where a data source's frames come from."""

    SEVENSCENES = "7scenes"
    TUM = "tum"
    GENERIC = "generic"
    """A dataset folder in the generic layout (:func:`maskmvs_ros.data.datasets.load_generic`)."""
    SYNTHETIC = "synthetic"
    """Sequences the synthetic generator renders at start."""


class LRSchedule(str, enum.Enum):
    """How a stage's learning rate moves over its steps."""

    CONSTANT = "constant"
    """The paper's: the stage's rate throughout."""
    COSINE = "cosine"
    """From the stage's rate down to ``lr_min_ratio`` times it, on a half cosine."""


class TrainPrecision(str, enum.Enum):
    """The precision of the training forward passes (weights, optimiser state and losses stay fp32)."""

    FP32 = "fp32"
    BF16 = "bf16"
    """bf16 autocast with channels_last networks: about 2-3x faster on CPUs with AMX / AVX512-BF16.

    On a CPU without those units bf16 is emulated: about 10x slower than fp32 (the trainer warns)."""
    AUTO = "auto"
    """bf16 on a CPU with bf16 units (AMX / AVX512-BF16) or a GPU with bf16, else fp32."""


class MaskNetLoss(str, enum.Enum):
    """MaskNet's loss against the ground-truth masks (:func:`maskmvs_ros.training.losses.mask_bce`)."""

    BCE = "bce"
    """The paper's pixel-wise binary cross-entropy."""
    BALANCED_BCE = "balanced_bce"
    """Each plane's positive and negative pixels weighted to count half each."""


class DispNetLoss(str, enum.Enum):
    """DispNet's multi-scale loss (:func:`maskmvs_ros.training.losses.inv_depth_l1`)."""

    INVERSE_L1 = "inverse_l1"
    """The paper's inverse-depth L1 (Eq. 4), 1/m."""
    RELATIVE_L1 = "relative_l1"
    """The same with each pixel's error divided by its GT inverse depth (to first order L1-rel)."""

    @property
    def log_key(self) -> str:
        """The name the loss is logged under (``log.jsonl``, ``maskmvs train plot``)."""
        return "l1_rel_inv" if self is DispNetLoss.RELATIVE_L1 else "l1_inv"


@dataclass
class DataSource:
    """One entry of the data mix.

    Attributes:
        kind: :class:`SourceKind` (a dataset folder, or generator sequences rendered at start).
        path: dataset folder (``../shared/...`` paths are relative to the repo).
        frames: python slice ``A:B[:step]`` of frames to use.
        weight: sampling weight of this source in the mix.
        sequences / frames_per_sequence / profile / seed: for ``synthetic``.
        low_texture_fraction / motion_blur: for ``synthetic``, as in
            :class:`maskmvs_ros.data.synthetic.sequence.SyntheticConfig`.
        trajectories: for ``synthetic``, camera motions given to the
            sequences in turn (``handheld``, ``forward``, ``sideways``,
            ``rotation``, ``orbit``).
        scale_range: this source's scene-scale range ``[lo, hi]``, in place
            of the run's ``scale_range`` (``[1, 1]`` keeps its scale).
        texture_photos / photo_fraction: for ``synthetic``, photographs as
            surface textures (see :mod:`maskmvs_ros.data.synthetic.photos`).
        room_scale: for ``synthetic`` indoor rooms, the walls' distance from
            the camera's region times this factor (>= 1), the objects unmoved.
    """

    kind: SourceKind = SourceKind.SEVENSCENES
    path: str = ""
    frames: str = ":"
    weight: float = 1.0
    sequences: int = 0
    frames_per_sequence: int = 30
    profile: str = "indoor"
    seed: int = 0
    low_texture_fraction: float = 0.2
    motion_blur: float = 0.0
    trajectories: list[str] = field(default_factory=lambda: ["handheld", "forward", "sideways"])
    scale_range: list[float] | None = None
    texture_photos: list[str] = field(default_factory=list)
    photo_fraction: float = 0.0
    room_scale: float = 1.0

    def validate(self, section: str = "data") -> DataSource:
        """Return self (``kind`` as a :class:`SourceKind`), or raise ConfigError naming ``section.field``."""
        if self.scale_range is not None:
            _check_scale_range(self.scale_range, f"{section}.scale_range")
        self.kind = parse_enum(SourceKind, self.kind, f"{section}.kind")
        if self.weight <= 0:
            raise ConfigError(f"{section}.weight: must be > 0, got {self.weight}")
        if self.kind is not SourceKind.SYNTHETIC and not self.path:
            raise ConfigError(f"{section}.path: required for kind {self.kind.value!r}")
        try:
            parse_frame_slice(self.frames)
        except DataError as err:
            raise ConfigError(f"{section}.frames: {err}") from err
        if not isinstance(self.trajectories, list) or not self.trajectories:
            raise ConfigError(
                f"{section}.trajectories: a non-empty list of trajectory kinds, got {self.trajectories!r}"
            )
        if self.kind is SourceKind.SYNTHETIC:  # the generator's own checks, before anything renders
            for trajectory in self.trajectories:
                try:
                    SyntheticConfig(
                        frames=self.frames_per_sequence,
                        profile=cast("DepthProfile", self.profile),  # a str: SyntheticConfig converts it
                        trajectory=cast("TrajectoryKind", trajectory),
                        low_texture_fraction=self.low_texture_fraction,
                        motion_blur=self.motion_blur,
                        texture_photos=tuple(self.texture_photos),
                        photo_fraction=self.photo_fraction,
                        room_scale=self.room_scale,
                    ).validate()
                except DataError as err:
                    raise ConfigError(
                        f"{section}: synthetic source with trajectories {self.trajectories}: {err}"
                    ) from err
        if self.kind is not SourceKind.SYNTHETIC and self.room_scale != 1.0:
            raise ConfigError(f"{section}.room_scale: only for synthetic sources, got {self.room_scale!r}")
        if self.kind is SourceKind.SYNTHETIC and self.sequences < 1:
            raise ConfigError(f"{section}.sequences: need >= 1 synthetic sequence, got {self.sequences}")
        return self


@dataclass
class TrainConfig:
    """Everything a training run needs (see ``config/training/*.yaml``).

    Attributes:
        model: the model to train (width, resolution, planes).
        planes: ``histogram`` (computed from the training depths at start,
            theta range below), ``inverse`` (uniform in inverse depth over
            ``plane_min/max_depth_m``), ``log`` (uniform in log depth over that
            range), ``paper`` or a planes YAML path.
        data / val: training mix and validation sources.
        batch_size, neighbours: tuples per step, neighbours per tuple (1-2).
        masknet_steps / dispnet_steps / joint_steps: iterations of the two
            paper stages and an optional joint fine-tune.
        dispnet_during_masknet: also train DispNet on detached current masks
            during stage 1 (costs ~12%; gives a usable model at any time).
        lr_masknet / lr_dispnet / lr_joint: Adam learning rates (paper 2e-4, 1e-4).
        lr_schedule: :class:`LRSchedule` of each stage's own rate, over that
            stage's steps (DispNet's side training during stage 1 stays constant).
        jitter: photometric jitter strength (0 = off).
        flip: probability of a left-right flip of a whole tuple (K and poses
            follow, see :func:`maskmvs_ros.training.samples._flip_tuple`).
        scale_range: ``[lo, hi]`` scene scale factors; each tuple's depths and
            camera positions are scaled by one drawn log-uniformly from it
            (``[1, 1]`` = off, see :func:`maskmvs_ros.training.samples._scale_tuple`).
        metric_baselines: choose each tuple's neighbours after its scale factor
            is drawn, with the keyframe baselines (m) holding in the scaled
            scene, as they do in the node; false chooses them in the unscaled
            scene, so a tuple's baseline grows with its scale and scaled-up far
            surfaces come with more parallax than the node will give them. No
            effect where the scale range is [1, 1]; the neighbours are chosen
            for the factor rounded to a power of 1.1.
        plane_ratio_range: ``[lo, hi]`` or null. When set, every tuple is
            swept with its own planes, with the model's spacing (uniform in log
            depth when its planes are, else in inverse depth), far / near
            drawn log-uniformly from the range, centred on the tuple's median
            depth times a factor from ``plane_centre_range``, and DispNet is trained plane-relative
            (:mod:`maskmvs_ros.core.plane_units`); null sweeps the weights' planes.
        plane_centre_range: ``[lo, hi]`` factors, drawn log-uniformly, between
            the tuple's median depth and its planes' geometric centre. Narrow
            (the default, 0.8-1.25) the network can learn that the scene sits
            at the middle of the planes, a prior that pulls fixed planes' depth
            to their centre and makes adaptive planes follow themselves; wide
            (e.g. 0.5-2) it cannot.
        checkpoint_every / eval_every / log_every: intervals in steps.
        snapshot_every: every this many steps also write the weights to
            ``<run_dir>/snapshots/step_NNNNNN.safetensors`` for a weight average along the run
            (stochastic weight averaging: ``maskmvs train average``); 0 writes none.
        threads: torch CPU threads.
        precision: :class:`TrainPrecision` of the forward passes.
        dispnet_loss: :class:`DispNetLoss`.
        dispnet_grad_weight: weight of the scale-invariant log-depth gradient term
            (:func:`maskmvs_ros.training.losses.log_gradient_l1`) added to DispNet's loss on its
            finest output; 0 (the paper's loss) adds none.
        masknet_loss: :class:`MaskNetLoss`.
    """

    model: ModelConfig = field(default_factory=ModelConfig)
    planes: str = "histogram"
    theta_min: float = 0.1
    theta_max: float = 1.0
    plane_min_depth_m: float = 0.5
    plane_max_depth_m: float = 10.0
    data: list[DataSource] = field(default_factory=list)
    val: list[DataSource] = field(default_factory=list)
    batch_size: int = 4
    neighbours: int = 2
    masknet_steps: int = 4000
    dispnet_steps: int = 1000
    joint_steps: int = 0
    dispnet_during_masknet: bool = True
    lr_masknet: float = 2e-4
    lr_dispnet: float = 1e-4
    lr_joint: float = 2e-5
    lr_schedule: LRSchedule = LRSchedule.CONSTANT
    lr_min_ratio: float = 0.05
    jitter: float = 1.0
    flip: float = 0.0
    scale_range: list[float] = field(default_factory=lambda: [1.0, 1.0])
    metric_baselines: bool = False
    plane_ratio_range: list[float] | None = None
    plane_centre_range: list[float] = field(default_factory=lambda: [0.8, 1.25])
    checkpoint_every: int = 100
    snapshot_every: int = 0
    eval_every: int = 250
    log_every: int = 10
    val_tuples: int = 16
    seed: int = 0
    threads: int = 2
    precision: TrainPrecision = TrainPrecision.FP32
    dispnet_loss: DispNetLoss = DispNetLoss.INVERSE_L1
    dispnet_grad_weight: float = 0.0
    masknet_loss: MaskNetLoss = MaskNetLoss.BCE

    def __post_init__(self) -> None:
        """The choices as enums from the start (strings from YAML, code or ``dataclasses.replace``)."""
        self.precision = parse_enum(TrainPrecision, self.precision, "precision")
        self.masknet_loss = parse_enum(MaskNetLoss, self.masknet_loss, "masknet_loss")
        self.dispnet_loss = parse_enum(DispNetLoss, self.dispnet_loss, "dispnet_loss")
        self.lr_schedule = parse_enum(LRSchedule, self.lr_schedule, "lr_schedule")

    def validate(self) -> TrainConfig:
        """Return self, or raise ConfigError naming the bad field (sources as ``data[i]`` / ``val[i]``)."""
        if self.neighbours not in (1, 2):
            raise ConfigError(f"neighbours: expected 1 or 2, got {self.neighbours}")
        for name in ("batch_size", "checkpoint_every", "eval_every", "log_every", "val_tuples"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be >= 1, got {getattr(self, name)}")
        for name in ("masknet_steps", "dispnet_steps", "joint_steps", "snapshot_every"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.lr_min_ratio <= 1.0:
            raise ConfigError(f"lr_min_ratio: a fraction in [0, 1], got {self.lr_min_ratio}")
        if not 0.0 <= self.flip <= 1.0:
            raise ConfigError(f"flip: a probability in [0, 1], got {self.flip}")
        _check_scale_range(self.scale_range, "scale_range")
        if not isinstance(self.metric_baselines, bool):
            raise ConfigError(f"metric_baselines: expected true or false, got {self.metric_baselines!r}")
        if self.plane_ratio_range is not None and (
            len(self.plane_ratio_range) != 2 or not 1.0 < self.plane_ratio_range[0] <= self.plane_ratio_range[1]
        ):
            raise ConfigError(
                f"plane_ratio_range: expected [lo, hi] far/near ratios with 1 < lo <= hi, got {self.plane_ratio_range}"
            )
        _check_scale_range(self.plane_centre_range, "plane_centre_range")
        if self.jitter < 0:
            raise ConfigError(f"jitter: must be >= 0, got {self.jitter}")
        if not 0.0 <= self.dispnet_grad_weight <= 10.0:
            raise ConfigError(f"dispnet_grad_weight: expected 0-10, got {self.dispnet_grad_weight}")
        if not self.data:
            raise ConfigError("data: the training mix is empty")
        self.data = [src.validate(f"data[{i}]") for i, src in enumerate(self.data)]
        self.val = [src.validate(f"val[{i}]") for i, src in enumerate(self.val)]
        return self

    @property
    def total_steps(self) -> int:
        """Steps of all stages together."""
        return self.masknet_steps + self.dispnet_steps + self.joint_steps

    def stage_at(self, step: int) -> tuple[str, int, int, float]:
        """(name, first step, length, learning rate) of the stage of 0-based ``step``.

        Stages are ``masknet``, ``dispnet`` and ``joint``; every step past the
        DispNet stage counts as ``joint``.
        """
        m, d = self.masknet_steps, self.dispnet_steps
        if step < m:
            return "masknet", 0, m, self.lr_masknet
        if step < m + d:
            return "dispnet", m, d, self.lr_dispnet
        return "joint", m + d, self.joint_steps, self.lr_joint

    def lr_at(self, step: int) -> float:
        """Learning rate of ``step`` (0-based) under ``lr_schedule``."""
        _, start, length, lr = self.stage_at(step)
        if self.lr_schedule is LRSchedule.CONSTANT or length <= 1:
            return lr
        progress = (step - start) / (length - 1)
        return lr * (self.lr_min_ratio + (1.0 - self.lr_min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress)))


def load_train_config(path: str | Path, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Load a training YAML, apply ``overrides`` (top-level keys), validate."""
    raw = load_yaml(path)
    raw.update(overrides or {})
    model = from_dict(ModelConfig, raw.pop("model", {}), "model")
    data = [from_dict(DataSource, d, f"data[{i}]", validate=False) for i, d in enumerate(raw.pop("data", []))]
    val = [from_dict(DataSource, d, f"val[{i}]", validate=False) for i, d in enumerate(raw.pop("val", []))]
    cfg = from_dict(TrainConfig, {**raw, "model": model, "data": data, "val": val})
    return cfg
