"""The depth node's parameters: one typed table shared by the node, replay and demo.

Each parameter has a type, a default, a description, a numeric range or a
set of choices, and whether it may change live (``ros2 param set``). The
node declares them with descriptors from this table; replay and demo read
the same ``config/maskmvs.yaml`` (``ros__parameters`` layout) through
:func:`load_params_file`, so both run with identical settings.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maskmvs_ros.core.estimator_config import EstimatorConfig, load_yaml
from maskmvs_ros.errors import ConfigError, DeprecatedParameterWarning
from maskmvs_ros.stream.keyframes import KeyframeConfig
from maskmvs_ros.stream.pose_buffer import PoseBufferConfig

__all__ = [
    "RENAMED",
    "DeprecatedParameterWarning",
    "upgrade_names",
    "ParamSpec",
    "PARAMS",
    "PARAMS_BY_NAME",
    "NodeParams",
    "validate_params",
    "load_params_file",
    "check_value",
]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default (its type is the parameter's type), doc, limits."""

    name: str
    default: Any
    description: str
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] | None = None
    live: bool = False


_Q = ("sensor_data", "reliable", "system_default")
PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "method",
        "maskmvs",
        "depth method: maskmvs (networks) or planesweep (classical, no weights)",
        choices=("maskmvs", "planesweep"),
    ),
    ParamSpec("weights", "", "safetensors weights path; empty = the shipped default"),
    ParamSpec("device", "auto", "auto | cpu | cuda | cuda:N (auto picks CUDA when available)"),
    ParamSpec("network_height", 0, "network input height in px (0 = the weights' / 240 for planesweep)", 0, 4096),
    ParamSpec("network_width", 0, "network input width in px (0 = the weights' / 320 for planesweep)", 0, 4096),
    ParamSpec(
        "planes",
        "auto",
        "planes swept: auto (the weights' / inverse), inverse, log, adaptive, paper or a planes YAML path",
    ),
    ParamSpec("plane_min_depth_m", 0.5, "nearest plane for 'inverse', 'log' and 'adaptive' (start), m", 0.01, 1000.0),
    ParamSpec(
        "plane_max_depth_m", 10.0, "farthest plane for 'inverse', 'log' and 'adaptive' (start), m", 0.02, 10000.0
    ),
    ParamSpec("num_planes", 16, "planesweep number of planes (maskmvs uses its weights')", 2, 256),
    ParamSpec("planesweep_cost", "zncc", "planesweep photometric cost", choices=("zncc", "sad")),
    ParamSpec("planesweep_window", 7, "planesweep cost window, px (odd)", 1, 31),
    ParamSpec("threads", 0, "CPU threads for inference (0 = torch default, the core count)", 0, 256),
    ParamSpec(
        "thread_mode",
        "auto",
        "neighbours: each neighbour's warp + MaskNet pass is a single-threaded task on a pool of 'threads' "
        "(output bytes independent of the thread count, robust on a loaded CPU); ops: torch's multi-threaded "
        "ops on one batched pass; auto: neighbours for maskmvs on a CPU, else ops",
        choices=("auto", "neighbours", "ops"),
    ),
    ParamSpec(
        "precision",
        "auto",
        "network precision: auto (bf16 on a CPU with AMX / AVX512-BF16, fp16 on CUDA, "
        "else fp32), fp32, bf16 or fp16 (CUDA only)",
        choices=("auto", "fp32", "bf16", "fp16"),
    ),
    ParamSpec(
        "compile",
        False,
        "torch.compile the networks for the fixed network size (CUDA: with CUDA graphs); the first frames compile",
    ),
    ParamSpec(
        "scale_fit",
        1.6,
        "photometric scale fit: each depth map is multiplied by the factor (per frame, then per cell), searched "
        "within 1/scale_fit..scale_fit, that best explains the neighbours' pixels; 0 = off",
        0.0,
        4.0,
    ),
    ParamSpec(
        "scale_fit_rows",
        6,
        "the scale fit's grid of cells (rows): each cell's own factor moves the frame's there by the cell's "
        "evidence, a smooth factor map; rows = cols = 1: one factor per frame",
        1,
        64,
    ),
    ParamSpec("scale_fit_cols", 8, "the scale fit's grid of cells (columns); see scale_fit_rows", 1, 64),
    ParamSpec(
        "scale_fit_prior_px",
        50.0,
        "the evidence (scored pixels, each weighted by the cell's gain over scale_fit_gain_ref) at which a cell's "
        "own scale counts half against the frame's (more: smoother)",
        1.0,
        1e6,
    ),
    ParamSpec(
        "scale_fit_gain_ref",
        0.1,
        "the relative drop of a cell's error from the frame's factor to the cell's own minimum at which its scored "
        "pixels count at face value in its evidence (a deeper drop counts more, a shallower one less); "
        "0 = every pixel counts 1; else 0.001-1",
        0.0,
        1.0,
    ),
    ParamSpec(
        "scale_fit_window",
        9,
        "the scale fit's local normalisation window, px at network size (odd): its photometric error ignores "
        "exposure, gain and vignetting changes between views; 0 = off, else odd, 3-63",
        0,
        63,
    ),
    ParamSpec(
        "scale_fit_contrast_floor",
        0.03,
        "the least local contrast of that normalisation, in per-image standard deviations",
        1e-4,
        10.0,
    ),
    ParamSpec(
        "scale_fit_min_gain",
        0.04,
        "the least relative drop of the scale fit's error from factor 1 that counts as a fit (frame and cells)",
        0.0,
        0.5,
    ),
    ParamSpec(
        "test_time_flip",
        False,
        "also estimate the left-right mirrored views (K and poses mirrored) and average the two depth maps: "
        "about twice the network time, a few percent lower error",
    ),
    ParamSpec("num_neighbours", 2, "neighbour keyframes per reference frame", 1, 8),
    ParamSpec(
        "fusion_frames",
        8,
        "temporal fusion: each estimate is averaged (inverse depth) with those of the last N frames that agree "
        "with it after reprojection into the new camera (static scene); 0 = off",
        0,
        32,
    ),
    ParamSpec(
        "fusion_tolerance",
        0.3,
        "temporal fusion: largest relative inverse-depth difference of a reprojected earlier estimate that is "
        "averaged in",
        0.01,
        1.0,
    ),
    ParamSpec("min_confidence", 0.0, "depth below this confidence is published as NaN (0..1)", 0.0, 1.0, live=True),
    ParamSpec(
        "output_resolution",
        "paired",
        "published depth size: paired (the integer divisor of the camera "
        "image nearest the network size, same aspect ratio, as RTAB-Map and depth_image_proc require), "
        "network, or camera (nearest resampling)",
        choices=("paired", "network", "camera"),
    ),
    ParamSpec(
        "publish_points", False, "also publish sensor_msgs/PointCloud2 XYZ in the optical frame on 'depth/points'"
    ),
    ParamSpec(
        "pose_source",
        "topic",
        "camera poses from the 'pose' topic or from /tf (world_frame to the image "
        "frame_id; camera_extrinsic and pose_is_body_frame apply to the topic only)",
        choices=("topic", "tf"),
    ),
    ParamSpec("world_frame", "map", "pose_source tf: the fixed frame camera poses are looked up in"),
    ParamSpec(
        "image_transport",
        "raw",
        "raw: subscribe 'image' (sensor_msgs/Image); compressed: 'image/compressed' "
        "(sensor_msgs/CompressedImage, JPEG or PNG)",
        choices=("raw", "compressed"),
    ),
    ParamSpec(
        "pose_type",
        "pose_stamped",
        "type of the 'pose' topic",
        choices=("pose_stamped", "pose_with_covariance", "odometry"),
    ),
    ParamSpec("pose_is_body_frame", False, "pose child frame uses the ROS body convention (x forward, z up)"),
    ParamSpec(
        "camera_extrinsic",
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        "static camera optical frame in the pose child frame: x y z qx qy qz qw (m)",
    ),
    ParamSpec(
        "input_qos",
        "reliable",
        "QoS of image/camera_info/pose subscriptions (sensor_data for best-effort publishers)",
        choices=_Q,
    ),
    ParamSpec("output_qos", "reliable", "QoS of depth/confidence/points publishers", choices=_Q),
    ParamSpec(
        "pose_wait_s",
        0.5,
        "longest wait of an image for a pose at or after its stamp (and its camera_info), s "
        "(wall time live, bag time in replay); covers SLAM latency",
        0.001,
        10.0,
    ),
    ParamSpec("max_pose_dt_s", 0.05, "largest image-to-pose time offset used for association, s", 0.0001, 10.0),
    ParamSpec("max_speed_m_s", 5.0, "faster camera translation is a tracking jump, m/s", 0.01, 1000.0),
    ParamSpec("max_angular_speed_deg_s", 360.0, "faster camera rotation is a tracking jump, deg/s", 1.0, 100000.0),
    ParamSpec("max_keyframes", 30, "keyframes kept", 1, 1000),
    ParamSpec(
        "keyframe_min_distance", 0.1, "pose distance from the last keyframe that makes a new one", 0.0, 10.0, live=True
    ),
    ParamSpec("optimal_baseline_m", 0.15, "preferred neighbour baseline, m", 0.001, 10.0, live=True),
    ParamSpec(
        "min_baseline_m",
        0.08,
        "shortest neighbour baseline, m (shorter baselines give unreliable depth)",
        0.0,
        10.0,
        live=True,
    ),
    ParamSpec("max_baseline_m", 0.5, "longest neighbour baseline, m", 0.001, 100.0, live=True),
    ParamSpec(
        "baseline_depth_m",
        0.0,
        "> 0: the *_baseline_m limits and keyframe_min_distance hold at this median scene depth and scale with"
        " the last estimate's median depth (bins and rooms with one setting), m; 0 = metric",
        0.0,
        1000.0,
        live=True,
    ),
    ParamSpec("max_rotation_deg", 30.0, "largest neighbour rotation, deg", 0.0, 180.0, live=True),
    ParamSpec("max_age_s", 20.0, "oldest usable keyframe, s", 0.01, 1e6, live=True),
    ParamSpec("max_gap_s", 1.0, "a longer pause between frames resets the keyframes, s", 0.01, 1e6),
    ParamSpec(
        "max_image_pixels", 4096 * 4096, "larger images / camera_infos are refused before allocating, px", 1, 2**31
    ),
    ParamSpec("diagnostics_period_s", 1.0, "period of /diagnostics, s", 0.05, 60.0),
)
PARAMS_BY_NAME = {p.name: p for p in PARAMS}

RENAMED: dict[str, str] = {
    "plane_min_depth": "plane_min_depth_m",
    "plane_max_depth": "plane_max_depth_m",
    "pose_wait": "pose_wait_s",
    "max_pose_dt": "max_pose_dt_s",
    "max_speed": "max_speed_m_s",
    "max_angular_speed": "max_angular_speed_deg_s",
    "optimal_baseline": "optimal_baseline_m",
    "min_baseline": "min_baseline_m",
    "max_baseline": "max_baseline_m",
    "max_age": "max_age_s",
    "max_gap": "max_gap_s",
    "diagnostics_period": "diagnostics_period_s",
}
"""Old parameter names -> the new ones, which carry their unit. The old names are still accepted (params files,
``-p``, ``--set``) with a :class:`DeprecatedParameterWarning` naming the new one; a later release drops them."""


def upgrade_names(values: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """``values`` with each old name of :data:`RENAMED` replaced by its new one, and one notice per replacement.

    Raises:
        ConfigError: a parameter is given under both its old and its new name.
    """
    out: dict[str, Any] = {}
    notices = []
    for name, value in values.items():
        new = RENAMED.get(name)
        if new is None:
            out[name] = value
            continue
        if new in values:
            raise ConfigError(f"parameter {name}: the old name of {new}, which is given too; keep only {new}")
        notices.append(f"parameter {name} is deprecated; use {new} (same value and unit; the old name will be removed)")
        out[new] = value
    return out, notices


def _upgrade_with_warnings(values: Mapping[str, Any]) -> dict[str, Any]:
    out, notices = upgrade_names(values)
    for notice in notices:
        warnings.warn(notice, DeprecatedParameterWarning, stacklevel=3)
    return out


def check_value(spec: ParamSpec, value: Any) -> Any:
    """Return ``value`` coerced to the spec's type, or raise :class:`ConfigError` naming it."""
    d = spec.default
    name = spec.name
    if isinstance(d, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"parameter {name}: expected a bool, got {value!r}")
    elif isinstance(d, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"parameter {name}: expected an integer, got {value!r}")
    elif isinstance(d, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"parameter {name}: expected a number, got {value!r}")
        value = float(value)
    elif isinstance(d, str):
        if not isinstance(value, str):
            raise ConfigError(f"parameter {name}: expected a string, got {value!r}")
    elif isinstance(d, list):
        if (
            not isinstance(value, (list, tuple))
            or len(value) != len(d)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        ):
            raise ConfigError(f"parameter {name}: expected {len(d)} numbers, got {value!r}")
        value = [float(v) for v in value]
    if spec.min is not None and value < spec.min or spec.max is not None and value > spec.max:
        raise ConfigError(f"parameter {name}: {value!r} is outside [{spec.min}, {spec.max}]")
    if spec.choices is not None and value not in spec.choices:
        raise ConfigError(f"parameter {name}: expected one of {', '.join(spec.choices)}, got {value!r}")
    return value


@dataclass(frozen=True)
class NodeParams:
    """Validated parameter values plus the configs built from them."""

    values: dict[str, Any]

    def __getattr__(self, name: str) -> Any:
        try:
            return self.values[name]
        except KeyError as err:
            raise AttributeError(name) from err

    def estimator_config(self) -> EstimatorConfig:
        """The estimator's config from these values."""
        v = self.values
        return EstimatorConfig(
            method=v["method"],
            weights=v["weights"],
            device=v["device"],
            height=v["network_height"],
            width=v["network_width"],
            planes=v["planes"],
            plane_min_depth_m=v["plane_min_depth_m"],
            plane_max_depth_m=v["plane_max_depth_m"],
            num_planes=v["num_planes"],
            cost=v["planesweep_cost"],
            window=v["planesweep_window"],
            threads=v["threads"],
            thread_mode=v["thread_mode"],
            precision=v["precision"],
            compile=v["compile"],
            scale_fit=v["scale_fit"],
            scale_fit_rows=v["scale_fit_rows"],
            scale_fit_cols=v["scale_fit_cols"],
            scale_fit_prior_px=v["scale_fit_prior_px"],
            scale_fit_gain_ref=v["scale_fit_gain_ref"],
            scale_fit_window=v["scale_fit_window"],
            scale_fit_contrast_floor=v["scale_fit_contrast_floor"],
            scale_fit_min_gain=v["scale_fit_min_gain"],
            test_time_flip=v["test_time_flip"],
        ).validate()

    def keyframe_config(self) -> KeyframeConfig:
        """The keyframe buffer's config from these values."""
        v = self.values
        return KeyframeConfig(
            max_keyframes=v["max_keyframes"],
            keyframe_min_distance=v["keyframe_min_distance"],
            optimal_baseline=v["optimal_baseline_m"],
            min_baseline=v["min_baseline_m"],
            max_baseline=v["max_baseline_m"],
            max_rotation_deg=v["max_rotation_deg"],
            max_age_s=v["max_age_s"],
            max_gap_s=v["max_gap_s"],
            max_speed_m_s=v["max_speed_m_s"],
            max_speed_deg_s=v["max_angular_speed_deg_s"],
            baseline_depth_m=v["baseline_depth_m"],
        ).validate()

    def pose_buffer_config(self) -> PoseBufferConfig:
        """The pose buffer's config from these values."""
        v = self.values
        return PoseBufferConfig(
            max_pose_dt_s=v["max_pose_dt_s"],
            max_speed_m_s=v["max_speed_m_s"],
            max_speed_deg_s=v["max_angular_speed_deg_s"],
        ).validate()

    def replace(self, **changes: Any) -> NodeParams:
        """A copy with ``changes`` validated and applied (old names of :data:`RENAMED` warn)."""
        return validate_params({**self.values, **_upgrade_with_warnings(changes)})


def validate_params(values: dict[str, Any] | None = None) -> NodeParams:
    """Defaults overlaid with ``values``; unknown names and bad values raise :class:`ConfigError`.

    An old name of :data:`RENAMED` is taken for its new one, with a :class:`DeprecatedParameterWarning`.
    """
    values = _upgrade_with_warnings(values or {})
    unknown = sorted(set(values) - set(PARAMS_BY_NAME))
    if unknown:
        raise ConfigError(f"parameter {unknown[0]}: unknown parameter (known: {', '.join(PARAMS_BY_NAME)})")
    out = {p.name: check_value(p, values.get(p.name, p.default)) for p in PARAMS}
    params = NodeParams(out)
    if out["min_baseline_m"] >= out["max_baseline_m"]:
        raise ConfigError(
            f"parameter min_baseline_m: {out['min_baseline_m']} must be < max_baseline_m {out['max_baseline_m']}"
        )
    if out["plane_min_depth_m"] >= out["plane_max_depth_m"]:
        raise ConfigError(
            f"parameter plane_min_depth_m: {out['plane_min_depth_m']} "
            f"must be < plane_max_depth_m {out['plane_max_depth_m']}"
        )
    params.estimator_config()
    params.keyframe_config()
    params.pose_buffer_config()
    return params


def load_params_file(path: str | Path, node_name: str = "maskmvs_node") -> NodeParams:
    """Read a ROS 2 parameters YAML (``<node or /**>: ros__parameters: {...}``)."""
    data = load_yaml(path)
    merged: dict[str, Any] = {}
    for key in ("/**", node_name, f"/{node_name}"):
        section = data.get(key)
        if section is None:
            continue
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ConfigError(f"params file {str(path)!r}: section {key!r} lacks a 'ros__parameters' mapping")
        merged.update(section["ros__parameters"])
    if not merged and data:
        raise ConfigError(
            f"params file {str(path)!r}: no section for {node_name!r} or '/**' (found {', '.join(map(str, data))})"
        )
    return validate_params(merged)


def as_yaml_defaults() -> dict[str, Any]:
    """The defaults in ``ros__parameters`` layout (for docs and tests)."""
    return {"maskmvs_node": {"ros__parameters": {p.name: p.default for p in PARAMS}}}
