"""``maskmvs bench``: per-frame timings, FLOPs and the ratio to a dense-matmul peak from the same run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from maskmvs_ros.atomic import atomic_output
from maskmvs_ros.errors import ConfigError

__all__ = ["register", "run"]


def _size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--size: expected HxW in pixels, got {text!r}") from err
    if h < 16 or w < 16:
        raise argparse.ArgumentTypeError(f"--size: need at least 16x16 px, got {text!r}")
    return h, w


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    p = subparsers.add_parser("bench", help="time warping, MaskNet and DispNet; FLOPs and GFLOP/s")
    p.add_argument("--width", type=float, action="append", help="model width multiplier (repeatable; default 0.25 and 1.0)")
    p.add_argument("--size", type=_size, action="append", help="HxW network resolution (repeatable; default 128x160 and 240x320)")
    p.add_argument("--neighbours", type=int, default=2, help="neighbour views per frame (default 2)")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    p.add_argument("--repeats", type=int, default=3, help="timed repeats per measurement (median)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = default)")
    p.add_argument("--no-messages", action="store_true", help="skip the msg_adapters conversion timings")
    p.add_argument("--json", help="also write the results as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark grid and print a table."""
    import torch

    from maskmvs_ros.bench import bench_messages, bench_model, matmul_peak_gflops
    from maskmvs_ros.device import resolve_device

    if args.neighbours < 1:
        raise ConfigError(f"--neighbours: need >= 1, got {args.neighbours}")
    if args.json and Path(args.json).exists() and not args.overwrite:
        raise ConfigError(f"--json: {args.json!r} exists; pass --overwrite to replace it")
    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    widths = args.width or [0.25, 1.0]
    sizes = args.size or [(128, 160), (240, 320)]
    peak = matmul_peak_gflops(device)
    print(f"device {device}, torch threads {torch.get_num_threads()}, dense matmul peak {peak:.1f} GFLOP/s (measured now)")
    header = f"{'width':>5} {'size':>8} {'N':>2} {'warp ms':>8} {'masknet':>8} {'dispnet':>8} {'total':>8} {'Hz':>6} {'GFLOP':>7} {'GFLOP/s':>8} {'of peak':>7}"
    print(header)
    rows = []
    for w in widths:
        for h, wd in sizes:
            r = bench_model(w, h, wd, args.neighbours, device, peak, args.repeats)
            rows.append(r.as_dict())
            print(f"{w:>5.2f} {f'{h}x{wd}':>8} {args.neighbours:>2} {r.warp_ms:>8.1f} {r.masknet_ms:>8.1f} {r.dispnet_ms:>8.1f} "
                  f"{r.total_ms:>8.1f} {r.hz:>6.2f} {r.gflop:>7.1f} {r.gflops_per_s:>8.1f} {r.peak_ratio:>7.2f}")
    result: dict[str, object] = {"device": str(device), "matmul_peak_gflops": peak, "rows": rows}
    if not args.no_messages:
        msgs = bench_messages()
        result["messages"] = msgs
        for k, v in msgs.items():
            print(f"{k}: {v:.3f} ms")
    if args.json:
        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps(result, indent=2))
    return 0
