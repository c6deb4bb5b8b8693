"""Loss and validation curves from a training ``log.jsonl`` to a PNG."""

from __future__ import annotations

import json
from pathlib import Path

from maskmvs_ros.atomic import atomic_output
from maskmvs_ros.errors import ConfigError
from maskmvs_ros.training.train_config import DispNetLoss

__all__ = ["plot_log"]


def plot_log(log_path: Path, out: Path, overwrite: bool = False) -> Path:
    """Draw training losses (BCE, the DispNet loss of the run) and validation L1-rel per step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not log_path.is_file():
        raise ConfigError(f"--run-dir: no log.jsonl at {str(log_path)!r}")
    if out.exists() and not overwrite:
        raise ConfigError(f"--out: {str(out)!r} exists; pass --overwrite to replace it")
    rows = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    relative_key = DispNetLoss.RELATIVE_L1.log_key
    relative = any(relative_key in r for r in rows)
    for ax, key, title in (
        (axes[0], "bce", "MaskNet BCE"),
        (axes[1], relative_key, "DispNet multi-scale relative L1")
        if relative
        else (axes[1], DispNetLoss.INVERSE_L1.log_key, "DispNet multi-scale L1 (1/m)"),
        (axes[2], "val_l1_rel", "validation L1-rel"),
    ):
        pts = [(r["step"], r[key]) for r in rows if key in r]
        if pts:
            ax.plot(*zip(*pts), marker="." if key.startswith("val") else None)
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    try:
        with atomic_output(out, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=80)
    finally:
        plt.close(fig)
    return out
