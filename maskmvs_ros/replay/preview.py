"""``--preview DIR``: PNGs of a replay for people (matplotlib Agg, no display needed).

* ``frame_<index>.png``: a strip of the reference image, ground truth,
  prediction and |error| (with GT), or reference, prediction and confidence
  (without); depth colour-mapped on one scale for GT and prediction, with
  colour bars in metres.
* ``contact_sheet.png``: reference, ground truth (if any) and prediction of
  every collected frame in a grid, one depth colour bar (m).
* ``error_vs_depth.png``: mean relative error against GT depth (log axis)
  for the method and the oracle median, with the pixel count per bin
  (from :meth:`maskmvs_ros.replay.report.MetricsCollector.curve`).

:class:`PreviewCollector` is a replay observer keeping every ``every``-th
published frame (or an even spread), at most ``max_frames`` of them (bounded memory).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # before pyplot: no display, deterministic rendering
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import colors

from maskmvs_ros.errors import ConfigError
from maskmvs_ros.replay.harness import FrameOutcome
from maskmvs_ros.replay.report import reduce_gt

__all__ = [
    "PreviewFrame",
    "PreviewCollector",
    "write_preview",
    "write_strip",
    "write_contact_sheet",
    "write_error_plot",
    "depth_range_m",
    "colourise",
]

DEPTH_CMAP = "turbo"
ERROR_CMAP = "magma"
_DPI = 100


@dataclass(frozen=True)
class PreviewFrame:
    """One published frame for the preview (prediction resolution for the depth maps)."""

    index: int
    stamp_ns: int
    image_hw3: np.ndarray
    depth_hw: np.ndarray  # published (filtered) depth, m
    confidence_hw: np.ndarray
    gt_hw: np.ndarray | None  # reduced to the depth resolution, m


class PreviewCollector:
    """Replay observer keeping every ``every``-th published frame, at most ``max_frames``.

    With ``every=0`` (automatic) it keeps every frame until ``max_frames`` are
    kept, then drops every other kept frame and keeps every 2nd (4th, ...)
    from then on: between ``max_frames / 2`` and ``max_frames`` frames, evenly
    spread over the run, without knowing its length in advance.
    """

    def __init__(self, every: int = 0, max_frames: int = 24) -> None:
        if every < 0 or max_frames < 1:
            raise ConfigError(f"preview: every={every} must be >= 0 (0 = automatic) and max_frames={max_frames} >= 1")
        self.auto = every == 0
        self.every, self.max_frames = max(int(every), 1), int(max_frames)
        self.frames: list[PreviewFrame] = []
        self._published = 0

    def __call__(self, outcome: FrameOutcome) -> None:
        """Collect one frame (frames without output or image are skipped)."""
        if outcome.output is None or outcome.image_hw3 is None:
            return
        position = self._published
        self._published += 1
        if position % self.every:
            return
        if len(self.frames) >= self.max_frames:
            if not self.auto:
                return
            while len(self.frames) >= max(self.max_frames, 2):  # thin out: keep positions, multiples of 2 * every
                self.every *= 2
                self.frames = [f for k, f in enumerate(self.frames) if k % 2 == 0]
            if len(self.frames) >= self.max_frames or position % self.every:  # max_frames 1: the first frame
                return
        out = outcome.output
        gt = None if outcome.gt_depth_hw is None else reduce_gt(outcome.gt_depth_hw, out.depth_hw.shape)
        self.frames.append(
            PreviewFrame(
                outcome.index,
                outcome.stamp_ns,
                np.array(outcome.image_hw3),
                out.depth_hw.copy(),
                out.confidence_hw.copy(),
                gt,
            )
        )


def depth_range_m(frames: list[PreviewFrame]) -> tuple[float, float]:
    """Shared colour range (m): 2nd-98th percentile of GT, else of the predictions."""
    source = [f.gt_hw for f in frames if f.gt_hw is not None] or [f.depth_hw for f in frames]
    values = np.concatenate([np.asarray(a, np.float64).ravel() for a in source]) if source else np.array([])
    values = values[np.isfinite(values) & (values > 0)]
    if values.size == 0:
        return 0.5, 10.0
    lo, hi = np.percentile(values, [2, 98])
    return float(lo), float(max(hi, lo * 1.01 + 1e-3))


def colourise(depth_hw: np.ndarray, vmin: float, vmax: float, cmap: str = DEPTH_CMAP) -> np.ndarray:
    """uint8 RGB of a depth map (m) on ``[vmin, vmax]``; NaN black."""
    rgba = plt.get_cmap(cmap)(colors.Normalize(vmin, vmax, clip=True)(np.nan_to_num(depth_hw, nan=vmin)))
    rgb = (rgba[..., :3] * 255).round().astype(np.uint8)
    rgb[~np.isfinite(depth_hw)] = 0
    return rgb


def _panel(
    ax: Any,
    image: np.ndarray,
    title: str,
    cmap: str | None = None,
    vmin: float | None = None,
    vmax: float | None = None,
    label: str | None = None,
    fig: Any = None,
) -> None:
    shown = ax.imshow(image, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()
    if label is not None:
        cbar = fig.colorbar(shown, ax=ax, fraction=0.046, pad=0.03)
        cbar.set_label(label, fontsize=8)
        cbar.ax.tick_params(labelsize=7)


def write_strip(path: Path, frame: PreviewFrame, vmin: float, vmax: float, method: str = "") -> Path:
    """One frame's strip (see the module docstring)."""
    masked = np.ma.masked_invalid
    panels: list[tuple[str, Any, Any, Any, Any, Any]] = [("reference", frame.image_hw3, None, None, None, None)]
    if frame.gt_hw is not None:
        err = np.abs(frame.depth_hw - frame.gt_hw)
        finite = err[np.isfinite(err)]
        emax = float(np.percentile(finite, 98)) if finite.size else 1.0
        panels += [
            ("ground truth", masked(frame.gt_hw), DEPTH_CMAP, vmin, vmax, "depth [m]"),
            (f"prediction {method}".strip(), masked(frame.depth_hw), DEPTH_CMAP, vmin, vmax, "depth [m]"),
            ("|prediction - GT|", masked(err), ERROR_CMAP, 0.0, max(emax, 1e-3), "error [m]"),
        ]
    else:
        panels += [
            (f"prediction {method}".strip(), masked(frame.depth_hw), DEPTH_CMAP, vmin, vmax, "depth [m]"),
            ("confidence", frame.confidence_hw, "viridis", 0.0, 1.0, "confidence"),
        ]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 2.9), dpi=_DPI)
    for ax, (title, image, cmap, lo, hi, label) in zip(axes, panels):
        _panel(ax, image, title, cmap, lo, hi, label, fig)
    fig.suptitle(f"frame {frame.index}  stamp {frame.stamp_ns / 1e9:.3f} s", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_contact_sheet(
    path: Path,
    frames: list[PreviewFrame],
    vmin: float,
    vmax: float,
    method: str = "",
    columns: int = 4,
    tile_height: int = 96,
) -> Path:
    """Grid of (reference | GT | prediction) tiles of ``frames`` with one depth colour bar (m)."""
    import cv2

    tiles = []
    for f in frames:
        ref = cv2.resize(
            f.image_hw3,
            (int(round(f.image_hw3.shape[1] * tile_height / f.image_hw3.shape[0])), tile_height),
            interpolation=cv2.INTER_AREA,
        )
        maps = ([f.gt_hw] if f.gt_hw is not None else []) + [f.depth_hw]
        coloured = [
            cv2.resize(
                colourise(m, vmin, vmax),
                (int(round(m.shape[1] * tile_height / m.shape[0])), tile_height),
                interpolation=cv2.INTER_NEAREST,
            )
            for m in maps
        ]
        tiles.append(np.concatenate([ref, *coloured], axis=1))
    width = max(t.shape[1] for t in tiles) if tiles else 2 * tile_height
    gap = 4
    rows = max(1, -(-len(tiles) // columns))
    sheet = np.full((rows * (tile_height + gap), columns * (width + gap), 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[
            r * (tile_height + gap) : r * (tile_height + gap) + tile_height,
            c * (width + gap) : c * (width + gap) + t.shape[1],
        ] = t
    fig, ax = plt.subplots(figsize=(sheet.shape[1] / _DPI + 1.4, sheet.shape[0] / _DPI + 0.8), dpi=_DPI)
    ax.imshow(sheet, interpolation="nearest")
    ax.set_axis_off()
    label = ", ".join(str(f.index) for f in frames[:12]) + (" ..." if len(frames) > 12 else "")
    panels = (
        "reference | ground truth | prediction" if frames and frames[0].gt_hw is not None else "reference | prediction"
    )
    ax.set_title(f"{method} {panels}, frames {label}".strip(), fontsize=9)
    mappable = plt.cm.ScalarMappable(colors.Normalize(vmin, vmax), DEPTH_CMAP)
    cbar = fig.colorbar(mappable, ax=ax, fraction=0.03, pad=0.02)
    cbar.set_label("depth [m]", fontsize=8)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def write_error_plot(path: Path, curve: dict[str, list], method: str = "") -> Path:
    """Mean relative error vs GT depth (method and oracle median), pixel counts below."""
    edges = np.asarray(curve["edges_m"], dtype=np.float64)
    centres = np.sqrt(edges[:-1] * edges[1:])
    pixels = np.asarray(curve["pixels"], dtype=np.float64)

    def arr(key: str) -> np.ndarray:
        return np.array([np.nan if v is None else v for v in curve[key]], dtype=np.float64)

    used = pixels > 0
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(6.4, 4.8), dpi=_DPI, sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    top.plot(centres[used], arr("abs_rel")[used], "o-", label=method or "prediction")
    top.plot(centres[used], arr("oracle_abs_rel")[used], "s--", label="oracle median")
    top.set_ylabel("mean |d - g| / g")
    top.set_xscale("log")
    top.grid(True, which="both", alpha=0.3)
    top.legend(fontsize=8)
    top.set_title("error vs ground-truth depth (pixels pooled over frames)", fontsize=10)
    bottom.bar(edges[:-1], pixels, width=np.diff(edges), align="edge", color="0.6")
    if used.any():
        first, last = np.flatnonzero(used)[[0, -1]]
        bottom.set_xlim(edges[first] / 1.1, edges[last + 1] * 1.1)
    bottom.set_ylabel("pixels")
    bottom.set_xlabel("ground-truth depth [m]")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_preview(
    out_dir: str | Path,
    collector: PreviewCollector,
    curve: dict[str, list] | None = None,
    method: str = "",
    max_strips: int | None = None,
) -> list[Path]:
    """Write the strips, the contact sheet and (with ``curve``) the error plot; returns the files written.

    The strips show at most ``max_strips`` frames spread over the collected ones (None = all).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = collector.frames
    vmin, vmax = depth_range_m(frames)
    written = []
    chosen = frames
    if max_strips is not None and len(frames) > max_strips:
        chosen = (
            [
                frames[k]
                for k in sorted({round(i * (len(frames) - 1) / max(max_strips - 1, 1)) for i in range(max_strips)})
            ]
            if max_strips > 0
            else []
        )
    written += [write_strip(out_dir / f"frame_{f.index:06d}.png", f, vmin, vmax, method) for f in chosen]
    if frames:
        written.append(write_contact_sheet(out_dir / "contact_sheet.png", frames, vmin, vmax, method))
    if curve is not None and any(curve["pixels"]):
        written.append(write_error_plot(out_dir / "error_vs_depth.png", curve, method))
    return written
