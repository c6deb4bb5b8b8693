"""Inference precision: ``auto | fp32 | bf16 | fp16`` and what ``auto`` picks on this machine.

``auto`` resolves to bf16 on a CPU with bf16 matrix units (AMX-BF16 or
AVX512-BF16), to fp16 on CUDA, and to fp32 otherwise. The reduced
precisions run the networks in autocast with weights cast once to that
dtype (and channels_last on CPU, where oneDNN's bf16 convolutions need it);
the warp and everything around the networks stay in float32.
"""

from __future__ import annotations

import enum
import functools
from pathlib import Path

import torch

from maskmvs_ros.errors import DeviceError

__all__ = ["Precision", "cpu_bf16_units", "cpu_bf16_convolutions", "resolve_precision"]

_CPUINFO = Path("/proc/cpuinfo")
_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


class Precision(str, enum.Enum):
    """Network precision; AUTO is resolved per device by :func:`resolve_precision`."""

    AUTO = "auto"
    FP32 = "fp32"
    BF16 = "bf16"
    FP16 = "fp16"

    @property
    def dtype(self) -> torch.dtype:
        """The torch dtype of a resolved precision."""
        if self is Precision.AUTO:
            raise ValueError("Precision.AUTO has no dtype; resolve it first")
        return {Precision.FP32: torch.float32, Precision.BF16: torch.bfloat16, Precision.FP16: torch.float16}[self]


def _cpuinfo_flags(text: str) -> set[str]:
    """The ``flags`` of the first processor in a /proc/cpuinfo text."""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return set(value.split())
    return set()


@functools.lru_cache(maxsize=1)
def cpu_bf16_units() -> str | None:
    """The name of this CPU's bf16 matrix unit (``amx_bf16`` or ``avx512_bf16``), or None.

    Asks torch's own CPU feature probe (what oneDNN will use) and falls back
    to the /proc/cpuinfo flags where torch lacks the probe.
    """
    probe = getattr(torch._C, "_cpu", None)
    amx = getattr(probe, "_is_amx_tile_supported", None)
    avx = getattr(probe, "_is_avx512_bf16_supported", None)
    if amx is not None and avx is not None:
        return "amx_bf16" if amx() else "avx512_bf16" if avx() else None
    try:
        flags = _cpuinfo_flags(_CPUINFO.read_text())
    except OSError:
        return None
    return next((f for f in _BF16_FLAGS if f in flags), None)


@functools.lru_cache(maxsize=1)
def cpu_bf16_convolutions() -> bool:
    """Whether oneDNN has bf16 convolution primitives on this CPU (AVX-512 BW/VL/DQ or AVX-NE-CONVERT).

    Without them (an AVX2-only AMD EPYC, say) torch still runs bf16
    convolutions, emulated, but oneDNN's own calls, such as the fused
    convolution + ReLU of :func:`maskmvs_ros.core.networks.blocks.fuse_activations`, raise.
    """
    probe = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return bool(probe()) if probe is not None else cpu_bf16_units() is not None


def resolve_precision(spec: Precision | str, device: torch.device) -> Precision:
    """Turn a precision spec into fp32, bf16 or fp16 for ``device``.

    Raises :class:`DeviceError` for fp16 on a CPU (no fast fp16 convolutions
    there) and for bf16 on a GPU that lacks bf16. An explicit bf16 on a CPU
    without bf16 units runs, emulated and slowly.
    """
    try:
        p = Precision(spec)
    except ValueError as err:
        raise DeviceError(f"precision: expected one of {', '.join(m.value for m in Precision)}, got {spec!r}") from err
    cuda = device.type == "cuda"
    if p is Precision.AUTO:
        if cuda:
            return Precision.FP16
        return Precision.BF16 if cpu_bf16_units() else Precision.FP32
    if p is Precision.FP16 and not cuda:
        raise DeviceError(f"precision: fp16 needs a CUDA device, got device {device}; use bf16 or fp32 on a CPU")
    if p is Precision.BF16 and cuda and not torch.cuda.is_bf16_supported():
        raise DeviceError(f"precision: bf16 requested but {torch.cuda.get_device_name(device)} has no bf16 support")
    return p
