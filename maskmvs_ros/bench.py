"""Benchmarks: per-frame time of warping, MaskNet and DispNet, FLOPs and achieved GFLOP/s.

Every ratio is measured within one run: the dense-matmul peak that the
networks are compared with is timed in the same process on the same device.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from maskmvs_ros.config import ModelConfig
from maskmvs_ros.geometry.warp import warp_to_planes
from maskmvs_ros.model import MaskMVSModel
from maskmvs_ros.planes import PAPER_HIST16_M

__all__ = ["BenchRow", "time_call", "matmul_peak_gflops", "bench_model", "bench_messages"]


@dataclass
class BenchRow:
    """Timings (ms per frame, median over repeats) of one configuration."""

    width: float
    height_px: int
    width_px: int
    neighbours: int
    device: str
    warp_ms: float
    masknet_ms: float
    dispnet_ms: float
    total_ms: float
    hz: float
    gflop: float
    gflops_per_s: float
    peak_ratio: float

    def as_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_call(fn: Callable[[], object], device: torch.device, repeats: int = 5, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` in seconds after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def matmul_peak_gflops(device: torch.device, n: int = 1024, repeats: int = 5) -> float:
    """Achieved GFLOP/s of a dense float32 ``n x n`` matmul on ``device``."""
    a = torch.randn(n, n, device=device)
    b = torch.randn(n, n, device=device)
    t = time_call(lambda: a @ b, device, repeats=repeats)
    return 2.0 * n**3 / t / 1e9


def _flops(fn: Callable[[], object]) -> float:
    with FlopCounterMode(display=False) as counter:
        fn()
    return float(counter.get_total_flops())


def bench_model(width: float, height: int, width_px: int, neighbours: int, device: torch.device,
                peak_gflops: float, repeats: int = 3) -> BenchRow:
    """Time warp + MaskNet + DispNet for one reference frame with ``neighbours`` views."""
    cfg = ModelConfig(planes_m=list(PAPER_HIST16_M), masknet_width=width, dispnet_width=width,
                      height=height, width=width_px)
    model = MaskMVSModel(cfg).to(device).eval()
    D = cfg.num_planes
    gen = torch.Generator().manual_seed(0)
    ref = torch.randn(1, 3, height, width_px, generator=gen).to(device)
    src = torch.randn(1, neighbours, 3, height, width_px, generator=gen).to(device)
    K = torch.tensor([[[0.9 * width_px, 0, width_px / 2], [0, 0.9 * width_px, height / 2], [0, 0, 1]]],
                     dtype=torch.float64, device=device)
    rel = torch.eye(4, dtype=torch.float64, device=device).repeat(1, neighbours, 1, 1)
    rel[..., 0, 3] = 0.1
    planes = torch.as_tensor(cfg.planes_m, dtype=torch.float32, device=device)
    with torch.inference_mode():
        warped, _ = warp_to_planes(src, K, rel, planes)
        masks = model.masks(ref, warped)
        t_warp = time_call(lambda: warp_to_planes(src, K, rel, planes), device, repeats)
        t_mask = time_call(lambda: model.masks(ref, warped), device, repeats)
        t_disp = time_call(lambda: model.dispnet(ref, masks), device, repeats)
        flop = _flops(lambda: model.masks(ref, warped)) + _flops(lambda: model.dispnet(ref, masks))
    total = t_warp + t_mask + t_disp
    gflops = flop / (t_mask + t_disp) / 1e9
    del D
    return BenchRow(width, height, width_px, neighbours, str(device), 1e3 * t_warp, 1e3 * t_mask, 1e3 * t_disp,
                    1e3 * total, 1.0 / total, flop / 1e9, gflops, gflops / peak_gflops)


def bench_messages(repeats: int = 20) -> dict[str, float]:
    """ms per call of the msg_adapters hot paths at 640x480 (rclpy message classes)."""
    from sensor_msgs.msg import Image
    from std_msgs.msg import Header

    from msg_adapters.flavours import rclpy_types
    from msg_adapters.image import depth_to_image, image_to_rgb

    rgb = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    msg = Image(height=480, width=640, encoding="rgb8", step=640 * 3, data=rgb.tobytes())
    depth = np.random.default_rng(1).uniform(0.5, 5, (480, 640)).astype(np.float32)
    types = rclpy_types()
    header = Header(frame_id="camera_optical_frame")
    cpu = torch.device("cpu")
    t_in = time_call(lambda: image_to_rgb(msg), cpu, repeats)
    t_out = time_call(lambda: depth_to_image(depth, header, types), cpu, repeats)
    return {"rgb8_640x480_to_numpy_ms": 1e3 * t_in, "depth_640x480_to_32FC1_msg_ms": 1e3 * t_out}
