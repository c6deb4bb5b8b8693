"""Photographs as periodic texture tiles (real image statistics for synthetic scenes).

As FlyingChairs and FlyingThings do for flow and stereo, surfaces of the
synthetic scenes can be covered with real photographs. A tile is a random
square crop of a photograph, resized to half the tile side and mirrored
into a 2 x 2 block, so it is periodic (seamless when a surface wraps its
metric UV coordinates around it) like the procedural tiles of
:mod:`maskmvs_ros.data.synthetic.textures`.

Photographs are training material only: they are read from folders given at
run time (``../shared/data/textures``) and never shipped.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from maskmvs_ros.errors import DataError

__all__ = ["PHOTO_SUFFIXES", "list_photos", "photo_tile"]

PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")


def list_photos(sources: Sequence[str | Path]) -> tuple[Path, ...]:
    """Every photograph under ``sources`` (folders searched recursively, or files), sorted.

    Raises :class:`DataError` when a source does not exist or nothing is found.
    """
    found: list[Path] = []
    for source in sources:
        p = Path(source).expanduser()
        if p.is_file():
            found.append(p)
        elif p.is_dir():
            found += [f for f in p.rglob("*") if f.suffix.lower() in PHOTO_SUFFIXES and f.is_file()]
        else:
            raise DataError(f"texture_photos: {str(p)!r} is neither a photograph nor a folder")
    if not found:
        raise DataError(f"texture_photos: no {'/'.join(PHOTO_SUFFIXES)} files under {[str(s) for s in sources]}")
    return tuple(sorted(set(found)))


@lru_cache(maxsize=64)
def _read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(f"texture_photos: cannot decode {str(path)!r}")
    return np.ascontiguousarray(bgr[..., ::-1])


def photo_tile(path: Path, rng: np.random.Generator, size: int) -> np.ndarray:
    """One periodic float32 (size, size, 3) albedo tile in [0, 1] from a photograph.

    The crop side is drawn from 40-100 % of the photograph's shorter side, so
    the detail scale varies; the crop is area-resized to ``size // 2`` px and
    mirrored into a 2 x 2 block. Draws: crop side, then its top-left corner.
    """
    rgb = _read_rgb(Path(path))
    h, w = rgb.shape[:2]
    half = size // 2
    if size % 2 or min(h, w) < half:
        raise DataError(
            f"photo_tile: tile size {size} needs an even size and a photograph of at least "
            f"{half} px a side, got {w}x{h} ({str(path)!r})"
        )
    side = int(rng.integers(max(half, int(0.4 * min(h, w))), min(h, w) + 1))
    y0, x0 = int(rng.integers(0, h - side + 1)), int(rng.integers(0, w - side + 1))
    crop = cv2.resize(rgb[y0 : y0 + side, x0 : x0 + side], (half, half), interpolation=cv2.INTER_AREA)
    block = np.concatenate([crop, crop[:, ::-1]], axis=1)
    tile = np.concatenate([block, block[::-1]], axis=0)
    return tile.astype(np.float32) / np.float32(255.0)
