"""Compute-device selection."""

from __future__ import annotations

import pytest
import torch

from maskmvs_ros.core.device import resolve_device
from maskmvs_ros.errors import DeviceError

needs_no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="checks the behaviour without CUDA")


@pytest.mark.parametrize("spec", ["cpu", "CPU", " cpu "])
def test_cpu(spec: str) -> None:
    assert resolve_device(spec) == torch.device("cpu")


@needs_no_cuda
def test_auto_without_cuda_is_cpu() -> None:
    assert resolve_device("auto") == torch.device("cpu")
    assert resolve_device() == torch.device("cpu")


@needs_no_cuda
@pytest.mark.parametrize("spec", ["cuda", "cuda:0", "CUDA:1"])
def test_cuda_without_cuda_raises(spec: str) -> None:
    with pytest.raises(DeviceError, match=rf"device: {spec!r} requested but CUDA is not available"):
        resolve_device(spec)


@pytest.mark.parametrize("spec", ["gpu", "mps", "", "cuda0", "0"])
def test_bad_spec_raises(spec: str) -> None:
    with pytest.raises(DeviceError, match=rf"expected auto, cpu, cuda or cuda:N, got {spec!r}"):
        resolve_device(spec)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_index_out_of_range() -> None:
    with pytest.raises(DeviceError, match="CUDA device"):
        resolve_device(f"cuda:{torch.cuda.device_count()}")
