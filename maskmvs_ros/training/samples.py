"""Training tuples: a reference plus 1-2 neighbours with GT depth, from in-memory frame stores.

Frames (real or pre-rendered synthetic) are resized once to the training
resolution and held in memory as uint8 images, float32 depth (m, NaN
invalid), camera-to-world poses (m) and K (px). Neighbours are chosen with
the keyframe buffer's baseline penalty (:func:`maskmvs_ros.stream.keyframes.select_neighbours`),
in the unscaled scene, or with ``metric_baselines`` in the scene after its
scale augmentation, so that the baselines are the node's in metres at every
scale (a far wall then comes with the short baseline it has in the node).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

import cv2
import numpy as np
import torch

from maskmvs_ros.core.geometry.poses import MIRROR_X_44, mirror_intrinsics, relative_pose
from maskmvs_ros.core.images import normalise_image
from maskmvs_ros.errors import DataError
from maskmvs_ros.stream.keyframes import KeyframeConfig, select_neighbours
from maskmvs_ros.types import PosedImage, SequenceFrame

__all__ = ["FrameStore", "TupleSampler", "Batch", "photometric_jitter", "SCALE_BIN_STEP"]

SCALE_BIN_STEP = 1.1
"""With ``metric_baselines`` a tuple's neighbours are chosen for its scale factor rounded to a power of this."""


@dataclass
class Batch:
    """One training batch.

    Attributes:
        ref_b3hw: normalised reference images.
        src_bn3hw: normalised neighbour images.
        K_b33: intrinsics (px) at training resolution.
        src_T_ref_bn44: reference-to-neighbour poses (m).
        depth_b1hw: GT depth (m), NaN invalid.
    """

    ref_b3hw: torch.Tensor
    src_bn3hw: torch.Tensor
    K_b33: torch.Tensor
    src_T_ref_bn44: torch.Tensor
    depth_b1hw: torch.Tensor


class FrameStore:
    """Frames of one sequence at the training resolution, for tuple sampling."""

    def __init__(self, frames: Iterable[SequenceFrame], height: int, width: int, name: str = "") -> None:
        """Collect ``frames``, which must already be ``height x width`` px (loaders take ``size=``)."""
        images, depths, poses, Ks, stamps = [], [], [], [], []
        for f in frames:
            if f.depth_hw is None:
                raise DataError(f"training sequence {name!r}: frame at {f.stamp_ns} ns has no depth")
            if f.image_hw3.shape[:2] != (height, width) or f.depth_hw.shape != (height, width):
                raise DataError(
                    f"training sequence {name!r}: frame at {f.stamp_ns} ns is {f.image_hw3.shape[:2]} px "
                    f"(depth {f.depth_hw.shape}), expected ({height}, {width})"
                )
            images.append(f.image_hw3)
            depths.append(f.depth_hw.astype(np.float32))
            poses.append(np.asarray(f.world_T_cam, dtype=np.float64))
            Ks.append(np.asarray(f.K_33, dtype=np.float64))
            stamps.append(int(f.stamp_ns))
        if len(images) < 2:
            raise DataError(f"training sequence {name!r}: need at least 2 frames, got {len(images)}")
        self.name = name
        self.images = np.stack(images)
        self.depths = np.stack(depths)
        self.poses = np.stack(poses)
        self.Ks = np.stack(Ks)
        self.stamps = np.asarray(stamps, dtype=np.int64)
        # This sequence's own scene-scale range (see TupleSampler.batch); None = the sampler's.
        self.scale_range: tuple[float, float] | None = None

    def __len__(self) -> int:
        return len(self.images)

    def view(self, i: int) -> PosedImage:
        """Frame ``i`` as a PosedImage (training resolution)."""
        return PosedImage(self.images[i], self.Ks[i], self.poses[i], int(self.stamps[i]))


def photometric_jitter(image_hw3: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """Random gain, gamma, per-channel colour gain, noise and JPEG re-compression (uint8 RGB).

    Geometry is untouched, so K and poses stay valid. JPEG at quality 20-90
    (half the time) mimics heavily compressed real captures such as TUM's.
    """
    x = image_hw3.astype(np.float32) / 255.0
    gain = rng.uniform(1 - 0.25 * strength, 1 + 0.25 * strength)
    gamma = rng.uniform(1 - 0.2 * strength, 1 + 0.2 * strength)
    colour = rng.uniform(1 - 0.06 * strength, 1 + 0.06 * strength, size=3).astype(np.float32)
    x = np.clip(x * gain * colour, 0, 1) ** gamma
    x = x + rng.normal(0, 0.01 * strength, size=x.shape).astype(np.float32)
    out = (np.clip(x, 0, 1) * 255 + 0.5).astype(np.uint8)
    if strength > 0 and rng.random() < 0.5:
        quality = int(rng.integers(20, 91))
        ok, buf = cv2.imencode(".jpg", out[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
        if ok:
            decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR)
            assert decoded is not None  # the JPEG was just encoded
            out = np.ascontiguousarray(decoded[:, :, ::-1])
    return out


class TupleSampler:
    """Draws (reference, neighbours) tuples from frame stores with the keyframe penalty."""

    def __init__(
        self,
        stores: list[FrameStore],
        weights: list[float],
        num_neighbours: int = 2,
        keyframes: KeyframeConfig | None = None,
        median_depth_m: float = 2.0,
        jitter: float = 1.0,
        flip: float = 0.0,
        scale_range: tuple[float, float] = (1.0, 1.0),
        seed: int = 0,
        metric_baselines: bool = False,
    ) -> None:
        if not stores:
            raise DataError("training data: no frame stores")
        self.stores = stores
        p = np.asarray(weights, dtype=np.float64)
        self.p = p / p.sum()
        self.num_neighbours = num_neighbours
        # Training draws from whole recorded sequences: no age limit.
        self.kf = replace(keyframes or KeyframeConfig(), max_age_s=1e9).validate()
        self.median_depth_m = median_depth_m
        self.jitter = jitter
        self.flip = flip
        self.scale_range = (float(scale_range[0]), float(scale_range[1]))
        self.metric_baselines = metric_baselines
        self.rng = np.random.default_rng(seed)
        self._pools: dict[tuple[int, int, int], list[int]] = {}

    def _pool(self, s: int, i: int, scale_bin: int = 0) -> list[int]:
        """Indices of the best 2N neighbours of frame ``i`` of store ``s`` (cached).

        The keyframe penalty ranks the candidates; drawing N of the best 2N
        adds variety. ``scale_bin`` k chooses them for the store's scene scaled
        by ``f = SCALE_BIN_STEP ** k``: the keyframe baselines (m) are divided by
        ``f`` so that they hold in metres once the scene is scaled, and so is
        ``baseline_depth_m``, because the scaled scene's median depth is ``f`` times the store's.
        """
        key = (s, i, scale_bin)
        if key not in self._pools:
            store = self.stores[s]
            kf = self.kf
            if scale_bin:
                f = SCALE_BIN_STEP**scale_bin
                kf = replace(kf.scaled(1.0 / f), baseline_depth_m=kf.baseline_depth_m / f)
            ref = store.view(i)
            cands = [store.view(j) for j in range(len(store)) if j != i and np.all(np.isfinite(store.poses[j]))]
            chosen = select_neighbours(
                ref.world_T_cam,
                ref.stamp_ns,
                cands,
                2 * self.num_neighbours,
                self.median_depth_m,
                ref.K_33,
                store.images.shape[1:3],
                kf,
            )
            self._pools[key] = [int(np.flatnonzero(store.stamps == n.stamp_ns)[0]) for n in chosen.neighbours]
        return self._pools[key]

    def _scale(self, store: FrameStore) -> float:
        """A scene scale factor, log-uniform in the store's ``scale_range`` (else the sampler's); 1 when off."""
        lo, hi = store.scale_range or self.scale_range
        if (lo, hi) == (1.0, 1.0):  # drawn only when on, so older configs draw as before
            return 1.0
        return math.exp(self.rng.uniform(math.log(lo), math.log(hi)))

    def _tuple(self) -> tuple[FrameStore, int, list[int], float | None]:
        """A store, reference index, neighbour indices and scale factor.

        The factor is None unless ``metric_baselines``; then it is the tuple's
        factor (1.0 when its range is off). A reference whose factor's bin has
        no neighbours is drawn again with a new factor (only rotation-only
        sequences have none, at every bin).
        """
        for _ in range(200):
            s = int(self.rng.choice(len(self.stores), p=self.p))
            store = self.stores[s]
            i = int(self.rng.integers(len(store)))
            if not np.all(np.isfinite(store.poses[i])):
                continue
            scale = self._scale(store) if self.metric_baselines else None
            scale_bin = round(math.log(scale) / math.log(SCALE_BIN_STEP)) if scale is not None else 0
            pool = self._pool(s, i, scale_bin)
            if pool:
                k = min(self.num_neighbours, len(pool))
                idx = [pool[j] for j in self.rng.choice(len(pool), size=k, replace=False)]
                while len(idx) < self.num_neighbours:
                    idx.append(idx[0])
                return store, i, idx, scale
        raise DataError("training data: no reference frame has a qualifying neighbour (check baselines)")

    def batch(self, batch_size: int) -> Batch:
        """Draw ``batch_size`` tuples.

        Each is left-right flipped with probability ``flip`` and, when
        its store's ``scale_range`` (else the sampler's) is not (1, 1),
        scaled by a factor drawn log-uniformly from it (see :func:`_scale_tuple`);
        with ``metric_baselines`` the factor is drawn in :meth:`_tuple`, before the neighbours are chosen.
        """
        refs, srcs, Ks, rel, deps = [], [], [], [], []
        for _ in range(batch_size):
            store, i, idx, scale = self._tuple()
            images = [store.images[k] for k in [i, *idx]]
            depth, K, poses = store.depths[i], store.Ks[i], [store.poses[k] for k in [i, *idx]]
            if self.rng.random() < self.flip:  # drawn always, so the flip rate leaves the other draws alone
                images, depth, K, poses = _flip_tuple(images, depth, K, poses)
            if scale is None:
                scale = self._scale(store)
            if scale != 1.0:
                depth, poses = _scale_tuple(depth, poses, scale)
            if self.jitter > 0:
                images = [photometric_jitter(im, self.rng, self.jitter) for im in images]
            refs.append(normalise_image(images[0]))
            srcs.append(torch.stack([normalise_image(im) for im in images[1:]]))
            Ks.append(K)
            rel.append(np.stack([relative_pose(poses[0], p) for p in poses[1:]]))
            deps.append(depth)
        return Batch(
            ref_b3hw=torch.stack(refs),
            src_bn3hw=torch.stack(srcs),
            K_b33=torch.as_tensor(np.stack(Ks), dtype=torch.float64),
            src_T_ref_bn44=torch.as_tensor(np.stack(rel), dtype=torch.float64),
            depth_b1hw=torch.as_tensor(np.stack(deps)).unsqueeze(1),
        )


def _flip_tuple(images: list[np.ndarray], depth_hw: np.ndarray, K_33: np.ndarray, poses: list[np.ndarray]):
    """Left-right flip of a whole tuple with K and camera-to-world poses kept consistent.

    Column u becomes ``W - 1 - u``, so ``cx`` becomes ``W - 1 - cx`` (and the skew changes sign); every pose
    gains a mirrored camera x axis (the relative poses stay proper rotations).
    All views share the training resolution, so one K serves the flip.
    """
    return (
        [np.ascontiguousarray(im[:, ::-1]) for im in images],
        np.ascontiguousarray(depth_hw[:, ::-1]),
        mirror_intrinsics(K_33, depth_hw.shape[1]),
        [p @ MIRROR_X_44 for p in poses],
    )


def _scale_tuple(depth_hw: np.ndarray, poses: list[np.ndarray], scale: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """Scale a tuple's whole scene by ``scale``: depths (m) and camera positions.

    Every pixel projects where it did, so the images stay valid, but metric
    depth now follows only from parallax and poses, not from how a scene
    looks: it counters the pull towards the training data's typical depth.
    """
    scaled = []
    for world_T_cam in poses:
        p = np.array(world_T_cam, dtype=np.float64)
        p[:3, 3] *= scale
        scaled.append(p)
    return depth_hw * np.float32(scale), scaled
