"""The precision parameter: validation, what ``auto`` picks, and bf16 accuracy against fp32 on real frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from maskmvs_ros.core.estimator import DepthEstimator
from maskmvs_ros.core.estimator_config import EstimatorConfig
from maskmvs_ros.core.networks.blocks import _FusedConvReLU
from maskmvs_ros.core.precision import (
    Precision,
    _cpuinfo_flags,
    cpu_bf16_convolutions,
    cpu_bf16_units,
    resolve_precision,
)
from maskmvs_ros.errors import ConfigError, DeviceError
from maskmvs_ros.stream.params import validate_params
from maskmvs_ros.types import PosedImage

CPU = torch.device("cpu")


class TestValidation:
    @pytest.mark.parametrize("value", ["auto", "fp32", "bf16", "fp16"])
    def test_every_choice_is_a_parameter(self, value: str) -> None:
        params = validate_params({"precision": value})
        assert params.estimator_config().precision is Precision(value)

    @pytest.mark.parametrize("value", ["float32", "half", "", "BF16"])
    def test_unknown_value_names_the_parameter(self, value: str) -> None:
        with pytest.raises(
            ConfigError, match=rf"parameter precision: expected one of auto, fp32, bf16, fp16, got {value!r}"
        ):
            validate_params({"precision": value})

    def test_estimator_config_refuses_a_bad_value(self) -> None:
        with pytest.raises(ConfigError, match="precision: expected one of auto, fp32, bf16, fp16, got 'fp8'"):
            EstimatorConfig(precision="fp8").validate()

    def test_fp16_on_a_cpu_is_refused(self) -> None:
        with pytest.raises(DeviceError, match="fp16 needs a CUDA device"):
            resolve_precision("fp16", CPU)
        with pytest.raises(DeviceError, match="fp16 needs a CUDA device"):
            DepthEstimator.from_config(EstimatorConfig(device="cpu", precision="fp16"))

    def test_explicit_precisions_on_a_cpu(self) -> None:
        assert resolve_precision("fp32", CPU) is Precision.FP32
        assert resolve_precision(Precision.BF16, CPU) is Precision.BF16

    def test_bf16_runs_on_any_cpu_fused_only_where_onednn_has_bf16(self) -> None:
        """bf16 depth on this CPU, emulated if need be; the probe says what oneDNN's fused call does.

        An AVX2-only AMD EPYC (session 13) has no oneDNN bf16 primitives: the fused convolution + ReLU raises
        there, so the estimator leaves MaskNet unfused.
        """
        est = DepthEstimator.from_config(EstimatorConfig(device="cpu", precision="bf16"))
        masknet = est.method.model.masknet  # type: ignore[attr-defined]
        fused = any(type(m).__name__ == "_FusedConvReLU" for m in masknet.modules())
        assert fused is cpu_bf16_convolutions()
        rng = np.random.default_rng(0)
        K = np.array([[150.0, 0.0, 79.5], [0.0, 150.0, 63.5], [0.0, 0.0, 1.0]])
        views = []
        for x_m in (0.0, 0.1):
            pose = np.eye(4)
            pose[0, 3] = x_m
            views.append(PosedImage(rng.integers(0, 256, (128, 160, 3), dtype=np.uint8), K, pose, 0))
        assert np.isfinite(est.estimate(views[0], views[1:]).depth_hw).all()
        conv = torch.nn.Conv2d(3, 4, 3).to(torch.bfloat16, memory_format=torch.channels_last)
        x = torch.zeros(1, 3, 8, 8, dtype=torch.bfloat16).contiguous(memory_format=torch.channels_last)
        call = _FusedConvReLU(conv)
        if cpu_bf16_convolutions():
            assert call(x).dtype is torch.bfloat16
        else:
            with pytest.raises(RuntimeError, match="bf16"):
                call(x)


class TestAuto:
    def test_cpu_follows_the_bf16_units(self) -> None:
        expected = Precision.BF16 if cpu_bf16_units() else Precision.FP32
        assert resolve_precision("auto", CPU) is expected

    @pytest.mark.skipif(not Path("/proc/cpuinfo").is_file(), reason="needs /proc/cpuinfo")
    def test_probe_agrees_with_proc_cpuinfo(self) -> None:
        flags = _cpuinfo_flags(Path("/proc/cpuinfo").read_text())
        assert (cpu_bf16_units() is not None) == bool(flags & {"amx_bf16", "avx512_bf16"})

    def test_cuda_auto_is_fp16(self) -> None:
        assert resolve_precision("auto", torch.device("cuda")) is Precision.FP16

    def test_cpuinfo_flags_parser(self) -> None:
        text = "processor\t: 0\nflags\t\t: fpu avx2 avx512_bf16 amx_tile\n\nprocessor\t: 1\nflags\t: fpu\n"
        assert _cpuinfo_flags(text) == {"fpu", "avx2", "avx512_bf16", "amx_tile"}
        assert _cpuinfo_flags("processor: 0\n") == set()

    def test_the_estimator_reports_its_precision(self) -> None:
        est = DepthEstimator.from_config(EstimatorConfig(device="cpu", precision="fp32"))
        assert est.precision is Precision.FP32 and "precision=fp32" in est.describe()
        auto = DepthEstimator.from_config(EstimatorConfig(device="cpu"))
        assert auto.precision is resolve_precision("auto", CPU)
        assert next(auto.method.model.parameters()).dtype == auto.precision.dtype


@pytest.mark.skipif(cpu_bf16_units() is None, reason="bf16 is only fast (and auto) on a CPU with bf16 units")
def test_bf16_depth_matches_fp32_on_real_frames(shared_data) -> None:
    """7-Scenes 640x480 frames at the shipped 160x128 and at 320x240: bf16 depth within a measured tolerance.

    Measured here (2026-12-16, session 7 code) for these frames, mean and p99 of |bf16 - fp32| / fp32:
    0.41% and 1.1% at 160x128 (the training size), 0.66% and 3.9% at 320x240.
    The bounds are about twice that. The networks are compared without the scale fit (a default since session
    14): a few of its cells can settle on another factor for a change of depth this small. Session 18, on an
    AVX512-BF16 machine with the session-17 weights at 160x128: mean 1.3% and p99 21% with the default cells,
    0.29% and 0.83% without the fit; with the session-18 weights and the fit, 0.21% / 0.61% at 160x128 and
    0.81% / 15.5% at 320x240. With the fit only the mean is bounded (by 3%), a guard against a fit that bf16
    throws off everywhere.
    """
    from maskmvs_ros.data.datasets.sevenscenes import load_sevenscenes

    frames = load_sevenscenes(shared_data / "7scenes-redkitchen", frames=slice(800, 830, 10))
    views = [PosedImage(f.image_hw3, f.K_33, f.world_T_cam, f.stamp_ns) for f in frames]
    assert views[0].image_hw3.shape == (480, 640, 3)
    for (h, w), max_mean, max_p99 in (((0, 0), 0.008, 0.025), ((240, 320), 0.013, 0.08)):
        fp32 = DepthEstimator.from_config(
            EstimatorConfig(device="cpu", precision="fp32", height=h, width=w, scale_fit=0)
        )
        bf16 = DepthEstimator.from_config(
            EstimatorConfig(device="cpu", precision="bf16", height=h, width=w, scale_fit=0)
        )
        a = fp32.estimate(views[1], [views[0], views[2]])
        b = bf16.estimate(views[1], [views[0], views[2]])
        rel = np.abs(b.depth_hw - a.depth_hw) / a.depth_hw
        assert rel.mean() < max_mean, (h, w, rel.mean())
        assert np.percentile(rel, 99) < max_p99, (h, w, np.percentile(rel, 99))
        assert np.abs(b.confidence_hw - a.confidence_hw).mean() < 0.005
        fitted = [
            DepthEstimator.from_config(EstimatorConfig(device="cpu", precision=p, height=h, width=w)).estimate(
                views[1], [views[0], views[2]]
            )
            for p in ("fp32", "bf16")
        ]
        assert (np.abs(fitted[1].depth_hw - fitted[0].depth_hw) / fitted[0].depth_hw).mean() < 0.03, (h, w)
