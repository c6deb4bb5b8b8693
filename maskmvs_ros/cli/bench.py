"""``maskmvs bench``: end-to-end rate from Image message to depth message, a same-run baseline, a roofline."""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from maskmvs_ros.atomic import atomic_output
from maskmvs_ros.errors import ConfigError

__all__ = ["register", "run"]

_STAGES = ("upload", "warp", "masknet", "dispnet")


def _size(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected HxW in pixels, got {text!r}") from err
    if h < 16 or w < 16:
        raise argparse.ArgumentTypeError(f"need at least 16x16 px, got {text!r}")
    return h, w


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    p = subparsers.add_parser("bench", help="end-to-end depth rate, per-stage times, baseline speedup, roofline")
    p.add_argument(
        "--size",
        type=_size,
        action="append",
        help="HxW network resolution, one profile each (repeatable; default 128x160 and 240x320)",
    )
    p.add_argument(
        "--width",
        type=float,
        help="bench a randomly initialised model of this width (1.0 = the paper's) instead of the weights",
    )
    p.add_argument("--weights", default="", help="weights file (default: the shipped weights)")
    p.add_argument("--camera", type=_size, default=(480, 640), help="HxW of the camera images (default 480x640)")
    p.add_argument("--neighbours", type=int, default=2, help="neighbour views per frame (default 2)")
    p.add_argument("--precision", default="auto", help="auto | fp32 | bf16 | fp16 (default auto)")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0 = the core count)")
    p.add_argument(
        "--thread-mode",
        default="auto",
        choices=("auto", "neighbours", "ops"),
        help="the thread_mode parameter (default auto: neighbours on a CPU); the baseline always uses ops",
    )
    p.add_argument("--frames", type=int, default=12, help="timed frames per profile (default 12)")
    p.add_argument("--warmup", type=int, default=4, help="untimed frames that fill the keyframe buffer first")
    p.add_argument("--repeats", type=int, default=5, help="repeats of each stage timing (median)")
    p.add_argument("--peak-n", type=int, default=2048, help="matrix size of the matmul peaks (default 2048)")
    p.add_argument("--no-baseline", action="store_true", help="skip the pre-issue-13 baseline run")
    p.add_argument("--no-messages", action="store_true", help="skip the maskmvs_ros.msgs conversion timings")
    p.add_argument(
        "--test-time-flip",
        action="store_true",
        help="also bench each size with test_time_flip on (the mirrored views' second pass; no baseline, "
        "stages of one pass), after it in the same run",
    )
    p.add_argument(
        "--node",
        action="store_true",
        help="also run maskmvs_node (a subprocess; localhost DDS in ROS_DOMAIN_ID, default 87) on the same frames "
        "at --node-rate and report its overhead from /diagnostics: output latency minus estimator time",
    )
    p.add_argument("--node-rate", type=float, default=10.0, help="camera rate for --node, Hz (default 10)")
    p.add_argument("--node-seconds", type=float, default=30.0, help="how long --node plays, s (default 30)")
    p.add_argument("--json", help="also write the results as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    p.set_defaults(func=run)


def _peak_share(achieved: float, kind: str, peak: float) -> str:
    """``0.69 of the fp32 peak (75)``; well above 1 it says that this peak is no ceiling for the run.

    That is a precision the networks did not run in (an emulated bf16 peak on a CPU without bf16 units,
    fp32 beside a bf16 or TF32 run); the 5% margin keeps timing noise at the peak from saying so.
    """
    share = achieved / peak
    why = " (above it: the networks did not run in this precision)" if share > 1.05 else ""
    return f"{share:.2f} of the {kind} peak ({_gflops(peak)}){why}"


def _gflops(v: float) -> str:
    """A GFLOP/s figure: whole numbers, two digits below 10 (an emulated bf16 peak is a fraction of one)."""
    return f"{v:.0f}" if v >= 10 else f"{v:.2g}"


def _print_profile(r) -> None:
    print(
        f"\nprofile {r.name}: network {r.network_hw[0]}x{r.network_hw[1]}, camera {r.camera_hw[0]}x{r.camera_hw[1]}, "
        f"{r.neighbours} neighbours, width {r.width}, {r.frames} timed frames"
    )
    print(
        f"{'run':<10} {'precision':>9} {'threads':>15} {'e2e ms':>7} {'Hz':>6} {'decode':>7} {'estimate':>8} "
        f"{'output':>7} | "
        + " ".join(f"{s:>8}" for s in _STAGES)
        + f" {'sweep':>8} {'fusion':>8} {'scale':>8} {'warp %':>6}"
    )
    for label, t in (("this", r.run), ("baseline", r.baseline)):
        if t is None:
            continue
        st = t.stages_ms
        work = sum(st[k] for k in _STAGES)
        sweep, fusion, scale = (f"{st[k]:>8.1f}" if k in st else f"{'-':>8}" for k in ("sweep", "fusion", "scale"))
        print(
            f"{label:<10} {t.precision:>9} {t.threads:>15} {t.end_to_end_ms:>7.1f} {t.hz:>6.2f} {t.decode_ms:>7.1f} "
            f"{t.estimate_ms:>8.1f} {t.output_ms:>7.2f} | "
            + " ".join(f"{st[s]:>8.1f}" for s in _STAGES)
            + f" {sweep} {fusion} {scale} {100 * st['warp'] / work:>6.1f}"
        )
    print(
        "stages: ms on the last frame's inputs; with 'neighbours' threads, warp and masknet are every "
        "neighbour's single-threaded passes in a row and sweep is their concurrent wall time; fusion is the "
        "pipeline's temporal fusion (fusion_frames kept estimates); scale is the scale fit's factor map (scale_fit); "
        "warp % = warp / (upload + warp + masknet + dispnet)"
    )
    if r.speedup is not None:
        print(f"speedup over the baseline (end to end, same run): {r.speedup:.2f}x")
    peaks = "  ".join(_peak_share(r.achieved_gflops, k, v) for k, v in r.peaks_gflops.items())
    print(
        f"roofline: {r.gflop_per_frame:.1f} GFLOP per frame, "
        f"MaskNet + DispNet at {r.achieved_gflops:.0f} GFLOP/s = {peaks}"
    )


def run(args: argparse.Namespace) -> int:
    """Render the frames, bench every profile and print the tables."""
    import torch

    from maskmvs_ros.cli.bench_engine import bench_messages, bench_profile, matmul_peak_gflops, synthetic_messages
    from maskmvs_ros.core.device import resolve_device
    from maskmvs_ros.core.estimator_config import ModelConfig
    from maskmvs_ros.core.model import MaskMVSModel, save_weights
    from maskmvs_ros.core.planes import PAPER_HIST16_M
    from maskmvs_ros.core.precision import resolve_precision
    from maskmvs_ros.stream.params import validate_params

    for name in ("neighbours", "frames", "repeats", "peak_n"):
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')}: need >= 1, got {getattr(args, name)}")
    if args.warmup < 2:
        raise ConfigError(f"--warmup: need >= 2 frames to have a neighbour, got {args.warmup}")
    if args.json and Path(args.json).exists() and not args.overwrite:
        raise ConfigError(f"--json: {args.json!r} exists; pass --overwrite to replace it")
    if args.width is not None and args.weights:
        raise ConfigError("--width and --weights: give one of them")
    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    resolve_precision(args.precision, device)
    sizes = args.size or [(128, 160), (240, 320)]
    with tempfile.TemporaryDirectory(prefix="maskmvs-bench-") as tmp:
        weights = args.weights
        if args.width is not None:
            torch.manual_seed(0)
            cfg = ModelConfig(planes_m=list(PAPER_HIST16_M), masknet_width=args.width, dispnet_width=args.width)
            weights = str(save_weights(Path(tmp) / "random.safetensors", MaskMVSModel(cfg)))
        base = {
            "weights": weights,
            "device": args.device,
            "precision": args.precision,
            "threads": args.threads,
            "thread_mode": args.thread_mode,
            "num_neighbours": args.neighbours,
        }
        params = [validate_params({**base, "network_height": h, "network_width": w}) for h, w in sizes]
        n = args.peak_n
        peaks = {"fp32": matmul_peak_gflops(device, n=n), "bf16": matmul_peak_gflops(device, torch.bfloat16, n=n)}
        if device.type == "cuda":
            peaks["fp16"] = matmul_peak_gflops(device, torch.float16, n=n)
        print(
            f"device {device}, torch threads {torch.get_num_threads()}, dense {n}x{n} matmul peaks (measured now): "
            + ", ".join(f"{k} {_gflops(v)} GFLOP/s" for k, v in peaks.items())
        )
        print(f"rendering {args.warmup + args.frames} synthetic {args.camera[0]}x{args.camera[1]} frames ...")
        messages = synthetic_messages(args.camera, args.warmup + args.frames)
        results = []
        for (h, w), p in zip(sizes, params):
            r = bench_profile(f"{h}x{w}", p, messages, args.warmup, not args.no_baseline, args.repeats, peaks)
            results.append(r)
            _print_profile(r)
            if args.test_time_flip:
                flipped = validate_params({**p.values, "test_time_flip": True})
                rf = bench_profile(
                    f"{h}x{w} test_time_flip", flipped, messages, args.warmup, False, args.repeats, peaks
                )
                results.append(rf)
                _print_profile(rf)
                print(
                    f"test_time_flip at {h}x{w}: {rf.run.end_to_end_ms / r.run.end_to_end_ms:.2f}x the end-to-end "
                    f"time without it ({rf.run.hz:.2f} against {r.run.hz:.2f} Hz, same run)"
                )
        if args.node:
            from maskmvs_ros.cli.bench_node import node_overhead

            node_params = {k: v for k, v in base.items() if v not in ("", 0) and k != "num_neighbours"}
            node_params["num_neighbours"] = args.neighbours
            h, w = sizes[0]
            node_params.update(network_height=h, network_width=w)
            print(f"\nnode: maskmvs_node at {h}x{w}, {args.node_rate:g} Hz for {args.node_seconds:g} s ...")
            node = node_overhead(messages, node_params, args.node_rate, args.node_seconds)
            print(
                f"node ({node.frames_in} frames in, {node.frames_out} out): "
                f"output latency {node.output_latency_ms:.1f} ms, estimator {node.inference_ms:.1f} ms, "
                f"overhead {node.overhead_ms:.1f} ms = {100 * node.overhead_share:.1f}% of inference"
            )
            if node.inference_ms > 0.8e3 / args.node_rate:
                print(
                    f"note: inference ({node.inference_ms:.0f} ms) takes most of the camera period "
                    f"({1e3 / args.node_rate:.0f} ms): frames queue for the worker and the overhead includes that "
                    "wait; lower --node-rate to measure the node at a rate it keeps up with"
                )
    result: dict[str, object] = {
        "device": str(device),
        "threads": torch.get_num_threads(),
        "peaks_gflops": peaks,
        "profiles": [r.as_dict() for r in results],
    }
    if args.node:
        result["node"] = node.as_dict()
    if not args.no_messages:
        msgs = bench_messages()
        result["messages"] = msgs
        print("\n" + ", ".join(f"{k}: {v:.3f} ms" for k, v in msgs.items()))
    if args.json:
        with atomic_output(args.json) as tmp_json:
            tmp_json.write_text(json.dumps(result, indent=2))
    return 0
