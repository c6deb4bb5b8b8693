"""Synthetic posed RGB-D sequences: config, generator and photometric knobs.

``generate_sequence(SyntheticConfig(...))`` yields :class:`SequenceFrame`
records: uint8 RGB, exact GT z-depth (float32 m, NaN where no surface),
camera-to-world pose (NaN inside tracking-loss segments; the image is still
rendered from the true pose), ``K_33`` and integer-nanosecond stamps
(``start_ns + i / fps``). A seed reproduces the whole sequence bit for bit,
photometric noise included; scene, trajectory and photometry use separate
random streams of that seed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from maskmvs_ros.data.synthetic.photos import list_photos
from maskmvs_ros.data.synthetic.render import raycast, shade
from maskmvs_ros.data.synthetic.scene import PROFILES, DepthProfile, Scene
from maskmvs_ros.data.synthetic.trajectories import (
    Trajectory,
    TrajectoryKind,
    make_trajectory,
    tracking_lost_mask,
)
from maskmvs_ros.errors import DataError
from maskmvs_ros.types import SequenceFrame

__all__ = ["SyntheticConfig", "generate_sequence", "sequence_setup", "pinhole_K", "Photometry", "measure_fps"]


def pinhole_K(width: int, height: int, focal_px: float) -> np.ndarray:
    """Pinhole intrinsics (pixels) with the principal point at the image centre ``((W-1)/2, (H-1)/2)``."""
    return np.array([[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SyntheticConfig:
    """Parameters of one synthetic sequence (validated by :meth:`validate`).

    Attributes:
        width, height: image size in pixels.
        focal_px: focal length fx = fy in pixels (default ``0.9 * width``, about 58 deg horizontal FOV).
        frames: number of frames.
        profile: ``indoor`` (about 0.3-10 m) or ``outdoor`` (about 1-80 m, open sky).
        trajectory: ``handheld``, ``forward``, ``sideways``, ``rotation`` or ``orbit``.
        seed: reproduces the sequence bit for bit.
        fps: frame rate in Hz; ``start_ns`` the first stamp in ns.
        noise_sigma: std of additive Gaussian sensor noise, fraction of full scale.
        exposure_jitter: std of the log exposure gain (smooth AR(1) across frames).
        white_balance_jitter: std of the per-channel log gains (AR(1) across frames).
        motion_blur: shutter time as a fraction of the frame interval (0 = off);
            the image averages ``motion_blur_samples`` renders over the shutter.
        low_texture_fraction: probability that a wall / object is low-texture.
        min_depth, max_depth: depth range in m (default: the profile's);
            objects keep ``min_depth / 0.7`` from the path, hits past
            ``max_depth`` count as sky (NaN depth).
        n_objects: number of boxes, spheres and slanted planes (default random).
        tracking_loss: ``(start, length)`` frame segments whose pose is NaN.
        shading: Lambertian shading under a fixed light (else albedo only).
        texture_size: texture tile side in texels.
        texture_photos: folders or files of photographs for photo tiles.
        photo_fraction: probability that a textured surface wears a photo tile
            (needs ``texture_photos``; 0 = procedural textures only).
        scene_scale: metric scale of the whole scene: depths and camera
            positions are multiplied by it, the images stay the same (0.25
            turns a 0.4-5 m room into a 0.1-1.25 m near-range scene).
        room_scale: ``indoor`` only, >= 1: the walls' distance beyond the
            camera's walkable region times this factor, the objects where
            they would be (1.6: walls up to about 11 m away instead of 8.5 m);
            the default ``max_depth`` grows by the same factor.
    """

    width: int = 320
    height: int = 240
    focal_px: float | None = None
    frames: int = 100
    profile: DepthProfile = DepthProfile.INDOOR
    trajectory: TrajectoryKind = TrajectoryKind.HANDHELD
    seed: int = 0
    fps: float = 10.0
    start_ns: int = 1_000_000_000
    noise_sigma: float = 0.01
    exposure_jitter: float = 0.05
    white_balance_jitter: float = 0.02
    motion_blur: float = 0.0
    motion_blur_samples: int = 5
    low_texture_fraction: float = 0.2
    min_depth: float | None = None
    max_depth: float | None = None
    n_objects: int | None = None
    tracking_loss: tuple[tuple[int, int], ...] = ()
    shading: bool = True
    texture_size: int = 256
    texture_photos: tuple[str, ...] = ()
    photo_fraction: float = 0.0
    scene_scale: float = 1.0
    room_scale: float = 1.0

    def __post_init__(self) -> None:
        for name, enum in (("profile", DepthProfile), ("trajectory", TrajectoryKind)):
            value = getattr(self, name)
            if isinstance(value, str) and value in {e.value for e in enum}:
                object.__setattr__(self, name, enum(value))
        if isinstance(self.texture_photos, (list, str)):
            photos = [self.texture_photos] if isinstance(self.texture_photos, str) else self.texture_photos
            object.__setattr__(self, "texture_photos", tuple(str(p) for p in photos))
        try:
            object.__setattr__(self, "tracking_loss", tuple(tuple(s) for s in self.tracking_loss))
        except TypeError:
            pass  # reported by validate()

    @property
    def resolved_focal_px(self) -> float:
        """Focal length in pixels after applying the default."""
        return float(0.9 * self.width if self.focal_px is None else self.focal_px)

    @property
    def depth_range(self) -> tuple[float, float]:
        """(min_depth, max_depth) in m after applying the profile defaults."""
        spec = PROFILES[DepthProfile(self.profile)]
        return (
            spec.min_depth if self.min_depth is None else float(self.min_depth),
            spec.max_depth * self.room_scale if self.max_depth is None else float(self.max_depth),
        )

    def K_33(self) -> np.ndarray:
        """Intrinsics in pixels for ``width`` x ``height``."""
        return pinhole_K(self.width, self.height, self.resolved_focal_px)

    def validate(self) -> SyntheticConfig:
        """Raise :class:`DataError` naming the first bad field and its value; return self."""
        for name, enum in (("profile", DepthProfile), ("trajectory", TrajectoryKind)):
            if not isinstance(getattr(self, name), enum):
                raise DataError(
                    f"{name}: unknown value {getattr(self, name)!r}; choose one of {[e.value for e in enum]}"
                )
        for name in ("width", "height", "frames", "motion_blur_samples", "texture_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise DataError(f"{name}: must be an integer, got {value!r}")
        if self.width < 8 or self.height < 8:
            raise DataError(f"image size: width and height must be >= 8 px, got {self.width}x{self.height}")
        if self.frames < 1:
            raise DataError(f"frames: must be >= 1, got {self.frames}")
        f = self.resolved_focal_px
        if not np.isfinite(f) or f <= 0:
            raise DataError(f"focal_px: must be a positive number of pixels, got {self.focal_px}")
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise DataError(f"fps: must be positive, got {self.fps}")
        if int(self.start_ns) < 0:
            raise DataError(f"start_ns: must be >= 0, got {self.start_ns}")
        for name in ("noise_sigma", "exposure_jitter", "white_balance_jitter"):
            value = getattr(self, name)
            if not np.isfinite(value) or not 0.0 <= value <= 1.0:
                raise DataError(f"{name}: must be in [0, 1], got {value}")
        if not 0.0 <= self.motion_blur <= 1.0:
            raise DataError(f"motion_blur: shutter fraction must be in [0, 1], got {self.motion_blur}")
        if self.motion_blur_samples < 2:
            raise DataError(f"motion_blur_samples: must be >= 2, got {self.motion_blur_samples}")
        if not 0.0 <= self.low_texture_fraction <= 1.0:
            raise DataError(f"low_texture_fraction: must be in [0, 1], got {self.low_texture_fraction}")
        if not 0.0 <= self.photo_fraction <= 1.0:
            raise DataError(f"photo_fraction: must be in [0, 1], got {self.photo_fraction}")
        if self.photo_fraction > 0 and not self.texture_photos:
            raise DataError(f"photo_fraction: {self.photo_fraction} needs texture_photos (folders of photographs)")
        if not np.isfinite(self.scene_scale) or self.scene_scale <= 0:
            raise DataError(f"scene_scale: must be a positive factor, got {self.scene_scale}")
        if isinstance(self.room_scale, bool) or not isinstance(self.room_scale, (int, float)):
            raise DataError(f"room_scale: must be a number, got {self.room_scale!r}")
        if not (np.isfinite(self.room_scale) and self.room_scale >= 1.0):
            raise DataError(f"room_scale: must be a factor >= 1, got {self.room_scale}")
        if self.room_scale != 1.0 and self.profile is not DepthProfile.INDOOR:
            raise DataError(f"room_scale: {self.room_scale} needs the indoor profile, got {self.profile.value}")
        lo, hi = self.depth_range
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or lo >= hi:
            raise DataError(f"depth range: need 0 < min_depth < max_depth, got min_depth={lo}, max_depth={hi}")
        if self.n_objects is not None and self.n_objects < 0:
            raise DataError(f"n_objects: must be >= 0, got {self.n_objects}")
        if not isinstance(self.tracking_loss, tuple):
            raise DataError(f"tracking_loss: expected (start, length) pairs, got {self.tracking_loss!r}")
        for k, seg in enumerate(self.tracking_loss):
            if len(seg) != 2:
                raise DataError(f"tracking_loss[{k}]: expected (start, length), got {seg!r}")
        tracking_lost_mask(self.frames, self.tracking_loss)  # raises DataError for bad segments
        for k, (start, _) in enumerate(self.tracking_loss):
            if int(start) >= self.frames:
                raise DataError(f"tracking_loss[{k}]: start {start} is past the last frame {self.frames - 1}")
        return self


class Photometry:
    """Per-frame exposure / white-balance drift (AR(1), rho = 0.9) and sensor noise."""

    RHO = 0.9

    def __init__(self, config: SyntheticConfig, rng: np.random.Generator) -> None:
        self.config, self.rng = config, rng
        self.log_gain = 0.0
        self.log_wb = np.zeros(3)

    def apply(self, rgb_hw3: np.ndarray) -> np.ndarray:
        """Linear float RGB in [0, 1] -> uint8 with this frame's gains and fresh noise."""
        c, rng, rho = self.config, self.rng, self.RHO
        innov = np.sqrt(1.0 - rho * rho)
        self.log_gain = rho * self.log_gain + innov * c.exposure_jitter * rng.standard_normal()
        self.log_wb = rho * self.log_wb + innov * c.white_balance_jitter * rng.standard_normal(3)
        wb = np.exp(self.log_wb - self.log_wb.mean())
        gains = (255.0 * np.exp(self.log_gain) * wb).astype(np.float32)
        out = rgb_hw3 * gains  # 8-bit units from here on
        if c.noise_sigma > 0:
            noise = rng.standard_normal(out.shape, dtype=np.float32)
            out += np.multiply(noise, np.float32(255.0 * c.noise_sigma), out=noise)
        np.rint(out, out=out)
        return np.clip(out, 0.0, 255.0, out=out).astype(np.uint8)


def sequence_setup(config: SyntheticConfig) -> tuple[Scene, Trajectory, np.ndarray]:
    """Validate ``config`` and build its scene, trajectory and ``K_33`` (no rendering)."""
    config.validate()
    traj = make_trajectory(config.trajectory, config.seed, fps=config.fps, profile=config.profile)
    dense_t = np.arange(4 * config.frames + 1) / (4.0 * config.fps) - 0.5 / config.fps
    keep_out = traj.poses_at(dense_t)[:, :3, 3]
    lo, hi = config.depth_range
    scene = Scene.sample(
        np.random.default_rng([int(config.seed), 1]),
        config.profile,
        keep_out_n3=keep_out,
        low_texture_fraction=config.low_texture_fraction,
        n_objects=config.n_objects,
        min_depth=lo,
        max_depth=hi,
        texture_size=config.texture_size,
        photos=list_photos(config.texture_photos) if config.photo_fraction > 0 else (),
        photo_fraction=config.photo_fraction,
        room_scale=config.room_scale,
    )
    if not config.shading:
        scene = dataclasses.replace(scene, ambient=1.0)
    return scene, traj, config.K_33()


def generate_sequence(config: SyntheticConfig) -> Iterator[SequenceFrame]:
    """Yield ``config.frames`` synthetic :class:`SequenceFrame` records (lazily, one render each)."""
    scene, traj, K = sequence_setup(config)
    h, w = config.height, config.width
    lost = tracking_lost_mask(config.frames, config.tracking_loss)
    photometry = Photometry(config, np.random.default_rng([int(config.seed), 3]))
    dt = 1.0 / config.fps
    offsets = np.linspace(-0.5, 0.5, config.motion_blur_samples) * config.motion_blur * dt
    for i in range(config.frames):
        t = i * dt
        pose = traj.poses_at(np.array([t]))[0]
        hits = raycast(scene, K, pose, h, w)
        if config.motion_blur > 0:
            rgb = np.zeros((h, w, 3), dtype=np.float32)
            for sub_pose in traj.poses_at(t + offsets):
                rgb += shade(scene, raycast(scene, K, sub_pose, h, w))
            rgb /= np.float32(len(offsets))
        else:
            rgb = shade(scene, hits)
        world_T_cam = np.full((4, 4), np.nan) if lost[i] else pose.copy()
        world_T_cam[:3, 3] *= config.scene_scale
        yield SequenceFrame(
            stamp_ns=int(config.start_ns) + int(round(i * 1e9 / config.fps)),
            image_hw3=photometry.apply(rgb),
            K_33=K.copy(),
            world_T_cam=world_T_cam,
            depth_hw=hits.depth_hw * np.float32(config.scene_scale) if config.scene_scale != 1.0 else hits.depth_hw,
        )


def measure_fps(config: SyntheticConfig, single_thread: bool = True) -> float:
    """Frames per second of :func:`generate_sequence` for ``config`` (setup and first frame excluded).

    With ``single_thread`` OpenCV and torch are limited to one thread (numpy's
    ufuncs are single-threaded already; set ``OMP_NUM_THREADS=1`` before start
    to pin BLAS too).
    """
    import time

    import cv2

    if single_thread:
        import torch

        cv2.setNumThreads(1)
        torch.set_num_threads(1)
    frames = generate_sequence(config)
    next(frames)
    start = time.perf_counter()
    count = sum(1 for _ in frames)
    return count / max(time.perf_counter() - start, 1e-9)
