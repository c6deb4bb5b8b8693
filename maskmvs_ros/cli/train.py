"""``maskmvs train run|export|average|plot``: two-stage training, weights export, weight averages, curves."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from maskmvs_ros.errors import ConfigError, WeightsError

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train`` subcommand."""
    p = subparsers.add_parser("train", help="train MaskNet/DispNet, export and average weights, plot curves")
    sub = p.add_subparsers(dest="train_command", metavar="ACTION")
    sub.required = True
    r = sub.add_parser("run", help="train (resumable)")
    r.add_argument("--config", required=True, help="training YAML (see config/training/, experiments/)")
    r.add_argument("--run-dir", required=True, help="folder for checkpoint.pt and log.jsonl (outside the repo)")
    r.add_argument("--resume", action="store_true", help="continue from <run-dir>/checkpoint.pt")
    r.add_argument("--init-weights", help="start from a safetensors weights file with a fresh optimiser")
    r.add_argument(
        "--planes-from-config",
        action="store_true",
        help="with --init-weights: keep the networks, take the planes from the config (re-plane fine-tune)",
    )
    r.add_argument("--start-step", type=int, default=0, help="step to start at with --init-weights (selects the stage)")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=run)
    e = sub.add_parser("export", help="write safetensors weights from a checkpoint")
    e.add_argument("--run-dir", required=True)
    e.add_argument("--out", required=True)
    e.add_argument("--overwrite", action="store_true")
    e.set_defaults(func=run)
    a = sub.add_parser(
        "average",
        help="write the weight average (model soup) of exported weights files with one model config",
    )
    a.add_argument("weights", nargs="+", help="two or more safetensors weights files (fine-tunes of one init)")
    a.add_argument("--out", required=True)
    a.add_argument("--overwrite", action="store_true")
    a.set_defaults(func=run)
    pl = sub.add_parser("plot", help="draw loss and validation curves to PNG")
    pl.add_argument("--run-dir", required=True)
    pl.add_argument("--out", required=True)
    pl.add_argument("--overwrite", action="store_true")
    pl.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Dispatch ``train`` actions."""
    if args.train_command == "run":
        return _run(args)
    if args.train_command == "export":
        return _export(args)
    if args.train_command == "average":
        return _average(args)
    return _plot(args)


def _run(args: argparse.Namespace) -> int:
    from maskmvs_ros.training.train_config import load_train_config
    from maskmvs_ros.training.trainer import Trainer

    cfg = load_train_config(args.config)
    init = Path(args.init_weights) if args.init_weights else None
    if init is not None and args.resume:
        raise ConfigError("--init-weights and --resume: pick one (resume restores the optimiser too)")
    if args.planes_from_config and init is None:
        raise ConfigError(
            "--planes-from-config: needs --init-weights (a fresh run takes its planes from the config anyway)"
        )
    trainer = Trainer(
        cfg,
        Path(args.run_dir).expanduser(),
        init_weights=init,
        quiet=args.quiet,
        planes_from_config=args.planes_from_config,
    )
    if args.resume and not trainer.resume():
        print(f"maskmvs train: no checkpoint in {args.run_dir}; starting fresh")
    if init is not None:
        trainer.step = args.start_step
    trainer.run()
    return 0


def _export(args: argparse.Namespace) -> int:
    import dataclasses

    import torch

    from maskmvs_ros.core.estimator_config import ModelConfig
    from maskmvs_ros.core.model import MaskMVSModel, save_weights

    ckpt = Path(args.run_dir).expanduser() / "checkpoint.pt"
    if not ckpt.is_file():
        raise WeightsError(f"--run-dir: no checkpoint.pt in {str(ckpt.parent)!r}")
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    model = MaskMVSModel(ModelConfig(**json.loads(state["model_config"])))
    model.load_state_dict(state["model"])
    log = Path(args.run_dir).expanduser() / "log.jsonl"
    last = {}
    if log.is_file():
        for line in log.read_text().splitlines():
            rec = json.loads(line)
            if any(k.startswith("val_") for k in rec):
                last = rec
    prov = {"step": int(state["step"]), "last_validation": last, "config": dataclasses.asdict(model.config)}
    out = save_weights(args.out, model, provenance=prov, overwrite=args.overwrite)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, step {state['step']})")
    return 0


def _average(args: argparse.Namespace) -> int:
    from maskmvs_ros.training.average import average_weights

    out = average_weights(args.weights, args.out, overwrite=args.overwrite)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, the mean of {len(args.weights)} files)")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from maskmvs_ros.training.plot import plot_log

    out = plot_log(Path(args.run_dir).expanduser() / "log.jsonl", Path(args.out), overwrite=args.overwrite)
    print(f"wrote {out}")
    return 0
