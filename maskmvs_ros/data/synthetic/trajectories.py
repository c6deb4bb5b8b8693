"""Smooth camera trajectories for synthetic sequences.

World frame: z up, metres (see :mod:`maskmvs_ros.data.synthetic.scene`). Poses
are camera-to-world ``world_T_cam`` (4, 4) in the optical convention (x right,
y down, z forward). Orientation is built from yaw (about world z), pitch
(> 0 looks down) and roll of a body frame (x forward, y left, z up).

Every trajectory is a continuous function of time drawn from a seed (sums of
sines with random frequencies and phases), so it can be sampled at frame
times and in between (motion blur). All stay inside the profile's walkable
region ``ProfileSpec.walk_half_3`` around ``(0, 0, eye_height)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np

from maskmvs_ros.data.synthetic.scene import PROFILES, DepthProfile
from maskmvs_ros.errors import DataError

__all__ = [
    "TrajectoryKind",
    "Trajectory",
    "make_trajectory",
    "trajectory_poses",
    "handheld",
    "walking_forward",
    "sideways_scan",
    "near_pure_rotation",
    "camera_poses",
    "default_tracking_loss",
    "tracking_lost_mask",
    "apply_tracking_loss",
]

#: Rotation from the optical frame to the body frame (x fwd, y left, z up): columns are
#: the optical axes in body coordinates (x_cam = -y_body, y_cam = -z_body, z_cam = x_body).
BODY_R_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class TrajectoryKind(str, Enum):
    """Built-in camera motions."""

    HANDHELD = "handheld"  # small smooth translation and rotation with jitter
    FORWARD = "forward"  # walking forward along a closed loop
    SIDEWAYS = "sideways"  # lateral back-and-forth scan facing across the room
    ROTATION = "rotation"  # panning about the optical centre, translation <= ~2 mm
    ORBIT = "orbit"  # circling a point near the floor, looking down at it (object scans)


def camera_poses(pos_n3: np.ndarray, yaw_n: np.ndarray, pitch_n: np.ndarray, roll_n: np.ndarray) -> np.ndarray:
    """Camera-to-world poses (N, 4, 4) from positions (m) and yaw / pitch / roll (rad)."""
    cy, sy = np.cos(yaw_n), np.sin(yaw_n)
    cp, sp = np.cos(pitch_n), np.sin(pitch_n)
    cr, sr = np.cos(roll_n), np.sin(roll_n)
    n = len(yaw_n)
    Rz = np.zeros((n, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = cy, -sy, sy, cy, 1
    Ry = np.zeros((n, 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 2, 0], Ry[:, 2, 2], Ry[:, 1, 1] = cp, sp, -sp, cp, 1
    Rx = np.zeros((n, 3, 3))
    Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2], Rx[:, 0, 0] = cr, -sr, sr, cr, 1
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rz @ Ry @ Rx @ BODY_R_CAM
    T[:, :3, 3] = pos_n3
    return T


@dataclass(frozen=True)
class _Wave:
    """Bounded smooth signal: sum of sines, ``|value| <= amplitude``."""

    amps: np.ndarray
    freqs_hz: np.ndarray
    phases: np.ndarray

    @staticmethod
    def draw(rng: np.random.Generator, amplitude: float, f_lo: float, f_hi: float, n: int = 3) -> _Wave:
        w = rng.uniform(0.5, 1.0, n)
        return _Wave(amplitude * w / w.sum(), rng.uniform(f_lo, f_hi, n), rng.uniform(0.0, 2.0 * np.pi, n))

    def __call__(self, t_s: np.ndarray) -> np.ndarray:
        arg = 2.0 * np.pi * self.freqs_hz[None, :] * t_s[:, None] + self.phases[None, :]
        return np.sin(arg) @ self.amps


@dataclass(frozen=True)
class Trajectory:
    """A seeded, continuous camera motion; evaluate with :meth:`poses_at` or :meth:`poses`."""

    kind: TrajectoryKind
    seed: int
    fps: float
    profile: DepthProfile
    params: dict

    def poses_at(self, t_s: np.ndarray) -> np.ndarray:
        """Camera-to-world poses (N, 4, 4) at times ``t_s`` (seconds from the first frame)."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1)
        p = self.params
        eye = np.array([0.0, 0.0, PROFILES[self.profile].eye_height])
        zero = np.zeros_like(t)
        if self.kind is TrajectoryKind.FORWARD:
            phi = p["phi0"] + p["dir"] * p["omega"] * t
            a, b = p["axes"]
            pos = np.stack([a * np.cos(phi), b * np.sin(phi), p["bob"](t)], axis=1) + eye
            vel = np.stack([-a * np.sin(phi), b * np.cos(phi)], axis=1) * p["dir"]
            yaw = np.arctan2(vel[:, 1], vel[:, 0]) + p["yaw"](t)
        elif self.kind is TrajectoryKind.SIDEWAYS:
            y = p["span"] * np.sin(p["omega"] * t + p["phi0"])
            pos = np.stack([p["x0"] + p["jx"](t), y, p["jz"](t)], axis=1) + eye
            yaw = p["yaw0"] + p["yaw"](t)
        elif self.kind is TrajectoryKind.ORBIT:
            phi = p["phi0"] + p["dir"] * p["omega"] * t
            r = p["radius"]
            pos = (
                np.stack(
                    [p["center"][0] + r * np.cos(phi), p["center"][1] + r * np.sin(phi), p["z0"] + p["jz"](t)], axis=1
                )
                + eye
            )
            yaw = phi + np.pi + p["yaw"](t)
            pitch = np.arctan2(pos[:, 2] - p["target_z"], r) + p["pitch"](t)
            return camera_poses(pos, yaw, pitch, p["roll"](t))
        else:  # HANDHELD and ROTATION: around a fixed centre
            pos = p["center"] + np.stack([w(t) for w in p["trans"]], axis=1)
            yaw = p["yaw0"] + p["pan"] * np.sin(2.0 * np.pi * t / p["pan_period"] + p["phi0"]) + p["yaw"](t)
        pitch = p["pitch0"] + p["pitch"](t)
        roll = p["roll"](t) if "roll" in p else zero
        return camera_poses(pos, yaw, pitch, roll)

    def poses(self, n_frames: int) -> np.ndarray:
        """Poses (N, 4, 4) at frames ``0 .. n_frames - 1`` (``1 / fps`` apart)."""
        return self.poses_at(np.arange(int(n_frames)) / self.fps)


def make_trajectory(
    kind: TrajectoryKind | str,
    seed: int,
    *,
    fps: float = 10.0,
    profile: DepthProfile | str = DepthProfile.INDOOR,
) -> Trajectory:
    """Draw a trajectory of ``kind`` from ``seed`` for the walkable region of ``profile``.

    Speeds (indoor / outdoor): forward 0.5 / 1.3 m/s, sideways up to
    0.3 / 0.8 m/s, orbit 0.25 / 0.6 m/s, handheld a few cm/s, rotation
    panning up to about 20 deg/s. An orbit circles (radius 0.6-1.0 m indoors,
    2-3.5 m outdoors) around a point 0.3-1.0 m (outdoors 0.3-1.2 m) above the
    floor, looking at it, so the camera looks down by about 20-55 deg.
    """
    try:
        kind = TrajectoryKind(kind)
    except ValueError as err:
        raise DataError(
            f"trajectory: unknown kind {kind!r}; choose one of {[k.value for k in TrajectoryKind]}"
        ) from err
    try:
        profile = DepthProfile(profile)
    except ValueError as err:
        raise DataError(
            f"profile: unknown profile {profile!r}; choose one of {[p.value for p in DepthProfile]}"
        ) from err
    if not np.isfinite(fps) or fps <= 0:
        raise DataError(f"fps: must be positive, got {fps}")
    rng = np.random.default_rng([int(seed), 7])
    wx, wy, wz = PROFILES[profile].walk_half_3
    outdoor = profile is DepthProfile.OUTDOOR
    p: dict = {"pitch": _Wave.draw(rng, 0.03, 0.05, 0.3), "roll": _Wave.draw(rng, 0.02, 0.05, 0.3)}
    if kind is TrajectoryKind.FORWARD:
        a, b = 0.85 * wx, 0.85 * wy
        p.update(
            axes=(a, b),
            omega=(1.3 if outdoor else 0.5) / (0.5 * (a + b)),
            phi0=rng.uniform(0, 2 * np.pi),
            dir=float(rng.choice([-1.0, 1.0])),
            bob=_Wave.draw(rng, 0.015, 1.6, 2.0, 1),
            yaw=_Wave.draw(rng, 0.05, 0.1, 0.5),
            pitch0=rng.uniform(0.0, 0.15),
        )
    elif kind is TrajectoryKind.SIDEWAYS:
        span = 0.9 * wy
        facing = float(rng.choice([-1.0, 1.0]))
        p.update(
            span=span,
            omega=(0.8 if outdoor else 0.3) / span,
            phi0=rng.uniform(0, 2 * np.pi),
            x0=-0.6 * wx * facing,
            yaw0=0.0 if facing > 0 else np.pi,
            jx=_Wave.draw(rng, 0.03, 0.05, 0.3),
            jz=_Wave.draw(rng, 0.03, 0.05, 0.3),
            yaw=_Wave.draw(rng, 0.08, 0.03, 0.2),
            pitch0=rng.uniform(0.0, 0.15),
        )
    elif kind is TrajectoryKind.HANDHELD:
        amp = np.array([0.25, 0.2, 0.08])
        center = rng.uniform(-1.0, 1.0, 3) * (np.array([wx, wy, wz]) - amp - 0.005)
        center[2] += PROFILES[profile].eye_height
        trans = [_Wave.draw(rng, a, 0.05, 0.3) for a in amp]
        tremor = [_Wave.draw(rng, 0.0015, 1.0, 3.0, 2) for _ in amp]
        p.update(
            center=center,
            trans=[_sum(w, j) for w, j in zip(trans, tremor)],
            yaw0=rng.uniform(0, 2 * np.pi),
            pan=0.35,
            pan_period=rng.uniform(12.0, 20.0),
            phi0=rng.uniform(0, 2 * np.pi),
            yaw=_Wave.draw(rng, 0.05, 0.1, 1.0),
            pitch0=rng.uniform(0.0, 0.2),
        )
        p["pitch"] = _Wave.draw(rng, 0.12, 0.03, 0.5)
        p["roll"] = _Wave.draw(rng, 0.05, 0.05, 0.5)
    elif kind is TrajectoryKind.ORBIT:
        radius = rng.uniform(2.0, 3.5) if outdoor else rng.uniform(0.6, 1.0)
        room = np.array([max(wx - radius, 0.0), max(wy - radius, 0.0)])
        p.update(
            radius=radius,
            center=rng.uniform(-1.0, 1.0, 2) * room,
            z0=rng.uniform(-1.0, 1.0) * (wz - 0.03),
            jz=_Wave.draw(rng, 0.03, 0.05, 0.3),
            omega=(0.6 if outdoor else 0.25) / radius,
            phi0=rng.uniform(0, 2 * np.pi),
            dir=float(rng.choice([-1.0, 1.0])),
            target_z=rng.uniform(0.3, 1.2 if outdoor else 1.0),
            yaw=_Wave.draw(rng, 0.05, 0.05, 0.3),
        )
    else:  # ROTATION
        center = rng.uniform(-1.0, 1.0, 3) * (np.array([wx, wy, wz]) - 0.01)
        center[2] += PROFILES[profile].eye_height
        p.update(
            center=center,
            trans=[_Wave.draw(rng, 0.001, 0.05, 0.5) for _ in range(3)],
            yaw0=rng.uniform(0, 2 * np.pi),
            pan=0.7,
            pan_period=rng.uniform(12.0, 16.0),
            phi0=rng.uniform(0, 2 * np.pi),
            yaw=_Wave.draw(rng, 0.1, 0.05, 0.3),
            pitch0=rng.uniform(0.0, 0.15),
        )
        p["pitch"] = _Wave.draw(rng, 0.15, 0.03, 0.2)
    return Trajectory(kind, int(seed), float(fps), profile, p)


class _sum:
    """Sum of two bounded waves (picklable, unlike a lambda)."""

    def __init__(self, a: _Wave, b: _Wave) -> None:
        self.a, self.b = a, b

    def __call__(self, t_s: np.ndarray) -> np.ndarray:
        return self.a(t_s) + self.b(t_s)


def trajectory_poses(
    kind: TrajectoryKind | str,
    n_frames: int,
    seed: int,
    *,
    fps: float = 10.0,
    profile: DepthProfile | str = DepthProfile.INDOOR,
) -> np.ndarray:
    """Camera-to-world poses (N, 4, 4) of ``n_frames`` frames of a ``kind`` trajectory."""
    if int(n_frames) < 1:
        raise DataError(f"n_frames: must be >= 1, got {n_frames}")
    return make_trajectory(kind, seed, fps=fps, profile=profile).poses(n_frames)


def handheld(n_frames: int, seed: int, **kwargs) -> np.ndarray:
    """Handheld: +-25 cm slow drift, 1.5 mm tremor, +-20 deg pan, a few deg of tilt and roll."""
    return trajectory_poses(TrajectoryKind.HANDHELD, n_frames, seed, **kwargs)


def walking_forward(n_frames: int, seed: int, **kwargs) -> np.ndarray:
    """Walking forward around an elliptic loop, looking along the direction of travel."""
    return trajectory_poses(TrajectoryKind.FORWARD, n_frames, seed, **kwargs)


def sideways_scan(n_frames: int, seed: int, **kwargs) -> np.ndarray:
    """Lateral back-and-forth scan, looking across the room / scene."""
    return trajectory_poses(TrajectoryKind.SIDEWAYS, n_frames, seed, **kwargs)


def near_pure_rotation(n_frames: int, seed: int, **kwargs) -> np.ndarray:
    """Panning +-40 deg about the optical centre; the centre moves at most about 2 mm."""
    return trajectory_poses(TrajectoryKind.ROTATION, n_frames, seed, **kwargs)


def default_tracking_loss(n_frames: int) -> tuple[tuple[int, int], ...]:
    """Default lost segments ``(start, length)``: about 10 % of frames at 1/3 and 5 % at 2/3."""
    n = int(n_frames)
    if n < 3:
        return ((n - 1, 1),) if n >= 2 else ()
    first = (n // 3, max(1, n // 10))
    second = (max(first[0] + first[1] + 1, (2 * n) // 3), max(1, n // 20))
    return (first, second) if second[0] < n else (first,)


def tracking_lost_mask(n_frames: int, segments: Sequence[tuple[int, int]]) -> np.ndarray:
    """Boolean (N,): True for frames inside any ``(start, length)`` segment."""
    lost = np.zeros(int(n_frames), dtype=bool)
    for k, seg in enumerate(segments):
        try:
            start, length = (int(v) for v in seg)
        except (TypeError, ValueError) as err:
            raise DataError(f"tracking_loss[{k}]: expected (start, length) integers, got {seg!r}") from err
        if start < 0 or length < 1:
            raise DataError(f"tracking_loss[{k}]: need start >= 0 and length >= 1, got {seg!r}")
        lost[start : start + length] = True
    return lost


def apply_tracking_loss(poses_n44: np.ndarray, segments: Sequence[tuple[int, int]]) -> np.ndarray:
    """Copy of ``poses_n44`` with every pose inside a lost segment set to NaN."""
    out = np.array(poses_n44, dtype=np.float64, copy=True)
    out[tracking_lost_mask(len(out), segments)] = np.nan
    return out
