"""Camera trajectories (maskmvs_ros.data.synthetic.trajectories)."""

from __future__ import annotations

import numpy as np
import pytest

from maskmvs_ros.data.synthetic.scene import PROFILES
from maskmvs_ros.data.synthetic.trajectories import (
    TrajectoryKind,
    apply_tracking_loss,
    camera_poses,
    default_tracking_loss,
    handheld,
    make_trajectory,
    near_pure_rotation,
    sideways_scan,
    tracking_lost_mask,
    trajectory_poses,
    walking_forward,
)
from maskmvs_ros.errors import DataError

# median consecutive baseline at 10 Hz, metres: (low, high), for the indoor / outdoor profile
BASELINE_M = {
    ("indoor", "handheld"): (0.005, 0.03),
    ("indoor", "forward"): (0.04, 0.06),
    ("indoor", "sideways"): (0.015, 0.03),
    ("indoor", "rotation"): (0.0, 0.0005),
    ("indoor", "orbit"): (0.02, 0.03),
    ("outdoor", "handheld"): (0.005, 0.03),
    ("outdoor", "forward"): (0.11, 0.14),
    ("outdoor", "sideways"): (0.04, 0.08),
    ("outdoor", "rotation"): (0.0, 0.0005),
    ("outdoor", "orbit"): (0.05, 0.07),
}


def _rot_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    R = np.einsum("nji,njk->nik", Ra, Rb)
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def test_optical_convention_at_zero_yaw_pitch_roll() -> None:
    T = camera_poses(np.array([[1.0, 2.0, 3.0]]), np.zeros(1), np.zeros(1), np.zeros(1))[0]
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0])  # z forward = world +x
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0])  # x right = world -y
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1])  # y down = world -z
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])
    down = camera_poses(np.zeros((1, 3)), np.zeros(1), np.array([0.3]), np.zeros(1))[0]
    assert down[2, 2] < 0  # positive pitch looks down


@pytest.mark.parametrize("profile", ["indoor", "outdoor"])
@pytest.mark.parametrize("kind", [k.value for k in TrajectoryKind])
def test_trajectory_poses_are_valid_inside_the_region_with_sensible_baselines(kind: str, profile: str) -> None:
    poses = trajectory_poses(kind, 200, seed=3, profile=profile)
    assert poses.shape == (200, 4, 4) and np.all(np.isfinite(poses))
    R = poses[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_array_equal(poses[:, 3], np.broadcast_to([0, 0, 0, 1], (200, 4)))
    spec = PROFILES[profile]
    offset = np.abs(poses[:, :3, 3] - [0.0, 0.0, spec.eye_height])
    assert np.all(offset <= np.array(spec.walk_half_3) + 1e-9)
    baseline = np.median(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1))
    lo, hi = BASELINE_M[(profile, kind)]
    assert lo <= baseline <= hi, baseline
    assert np.all(_rot_angle_deg(R[:-1], R[1:]) < 5.0)  # smooth: under 5 deg per frame


def test_rotation_is_near_pure() -> None:
    poses = near_pure_rotation(300, seed=1)
    travel = np.linalg.norm(poses[:, :3, 3] - poses[0, :3, 3], axis=1)
    assert travel.max() < 0.005  # a few mm at most
    turn = _rot_angle_deg(poses[:-1, :3, :3], poses[1:, :3, :3])
    assert np.median(turn) > 0.5  # but clearly rotating (deg per frame)
    assert _rot_angle_deg(poses[:1, :3, :3], poses[:, :3, :3]).max() > 30.0


def test_forward_moves_along_the_optical_axis_and_sideways_across_it() -> None:
    fwd = walking_forward(100, seed=2)
    step = np.diff(fwd[:, :3, 3], axis=0)
    along = np.einsum("ni,ni->n", step, fwd[:-1, :3, 2]) / np.linalg.norm(step, axis=1)
    assert np.median(along) > 0.95
    side = sideways_scan(100, seed=2)
    step = np.diff(side[:, :3, 3], axis=0)
    across = np.abs(np.einsum("ni,ni->n", step, side[:-1, :3, 0])) / np.linalg.norm(step, axis=1)
    assert np.median(across) > 0.9


@pytest.mark.parametrize("seed", range(5))
def test_orbit_looks_down_at_a_fixed_point(seed: int) -> None:
    traj = make_trajectory("orbit", seed)
    poses = traj.poses(100)
    p = traj.params
    target = np.array([*p["center"], p["target_z"]])
    rays = target - poses[:, :3, 3]
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    assert np.all(np.einsum("ni,ni->n", rays, poses[:, :3, 2]) > np.cos(np.radians(8)))  # optical axis on target
    down_deg = np.degrees(np.arcsin(-poses[:, 2, 2]))
    assert np.all((down_deg > 15) & (down_deg < 60))
    swept = np.degrees(abs(p["omega"]) * 99 / traj.fps)
    assert swept > 90  # circles the point rather than standing still


def test_same_seed_same_poses_different_seed_different_poses() -> None:
    assert handheld(30, 5).tobytes() == handheld(30, 5).tobytes()
    assert not np.allclose(handheld(30, 5), handheld(30, 6))


def test_poses_are_continuous_in_time() -> None:
    traj = make_trajectory("forward", 0, fps=10.0)
    t = np.linspace(0.0, 2.0, 201)
    steps = np.linalg.norm(np.diff(traj.poses_at(t)[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.01  # 0.5 m/s * 10 ms, with margin
    np.testing.assert_array_equal(traj.poses_at(np.array([0.3]))[0], traj.poses(4)[3])


def test_tracking_loss_gives_nan_segments() -> None:
    poses = handheld(50, 0)
    segments = default_tracking_loss(50)
    assert len(segments) == 2
    lost = apply_tracking_loss(poses, segments)
    mask = tracking_lost_mask(50, segments)
    assert 0 < mask.sum() < 50
    assert np.all(np.isnan(lost[mask])) and np.all(np.isfinite(lost[~mask]))
    np.testing.assert_array_equal(lost[~mask], poses[~mask])
    runs = np.flatnonzero(np.diff(mask.astype(int)) == 1)
    assert len(runs) == 2  # two separate NaN segments
    assert np.isnan(apply_tracking_loss(poses, [(10, 3)])[10:13]).all()


@pytest.mark.parametrize(
    "call,field",
    [
        (lambda: trajectory_poses("spiral", 10, 0), "trajectory"),
        (lambda: trajectory_poses("handheld", 0, 0), "n_frames"),
        (lambda: trajectory_poses("handheld", 10, 0, fps=-1.0), "fps"),
        (lambda: trajectory_poses("handheld", 10, 0, profile="moon"), "profile"),
        (lambda: tracking_lost_mask(10, [(-1, 2)]), "tracking_loss"),
        (lambda: tracking_lost_mask(10, [(2, 0)]), "tracking_loss"),
    ],
)
def test_bad_trajectory_parameters_are_clear_errors(call, field: str) -> None:
    with pytest.raises(DataError, match=field):
        call()
