"""Synthetic sequence generator and its config (maskmvs_ros.data.synthetic.sequence)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maskmvs_ros.data.synthetic.render import render, to_uint8
from maskmvs_ros.data.synthetic.scene import DepthProfile
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence, sequence_setup
from maskmvs_ros.data.synthetic.trajectories import TrajectoryKind
from maskmvs_ros.errors import DataError
from maskmvs_ros.types import SequenceFrame

SMALL = SyntheticConfig(width=48, height=36, frames=4, seed=7, texture_size=64)


def _frames(**changes) -> list[SequenceFrame]:
    return list(generate_sequence(dataclasses.replace(SMALL, **changes)))


def test_frames_have_the_documented_types_stamps_and_units() -> None:
    frames = _frames()
    assert len(frames) == 4
    for i, f in enumerate(frames):
        assert isinstance(f, SequenceFrame)
        assert f.image_hw3.shape == (36, 48, 3) and f.image_hw3.dtype == np.uint8
        assert f.depth_hw.shape == (36, 48) and f.depth_hw.dtype == np.float32
        assert f.K_33.shape == (3, 3) and f.world_T_cam.shape == (4, 4)
        assert f.stamp_ns == 1_000_000_000 + i * 100_000_000  # 10 Hz from 1 s
        assert np.all(np.isfinite(f.world_T_cam))
        valid = np.isfinite(f.depth_hw)
        assert valid.mean() == 1.0  # indoor: closed room
        assert 0.3 * 0.7 <= f.depth_hw.min() and f.depth_hw.max() < 10.0
    np.testing.assert_allclose(frames[0].K_33, [[43.2, 0, 23.5], [0, 43.2, 17.5], [0, 0, 1]])


def test_same_seed_is_bitwise_identical_and_different_seed_differs() -> None:
    a, b, c = _frames(), _frames(), _frames(seed=8)
    for fa, fb in zip(a, b, strict=True):
        assert fa.image_hw3.tobytes() == fb.image_hw3.tobytes()
        assert fa.depth_hw.tobytes() == fb.depth_hw.tobytes()
        assert fa.world_T_cam.tobytes() == fb.world_T_cam.tobytes()
    assert a[0].image_hw3.tobytes() != c[0].image_hw3.tobytes()
    assert a[0].depth_hw.tobytes() != c[0].depth_hw.tobytes()


def test_without_photometric_knobs_the_image_is_the_plain_render() -> None:
    config = dataclasses.replace(SMALL, noise_sigma=0.0, exposure_jitter=0.0, white_balance_jitter=0.0)
    scene, traj, K = sequence_setup(config)
    for f, pose in zip(generate_sequence(config), traj.poses(config.frames), strict=True):
        rgb, depth = render(scene, K, pose, config.height, config.width)
        np.testing.assert_array_equal(f.image_hw3, to_uint8(rgb))
        np.testing.assert_array_equal(f.depth_hw, depth)


def test_noise_exposure_and_white_balance_change_the_image_not_the_depth() -> None:
    clean = _frames(noise_sigma=0.0, exposure_jitter=0.0, white_balance_jitter=0.0)
    noisy = _frames(noise_sigma=0.02, exposure_jitter=0.0, white_balance_jitter=0.0)
    diff = noisy[0].image_hw3.astype(float) - clean[0].image_hw3.astype(float)
    assert 0.8 * 0.02 * 255 < diff.std() < 1.2 * 0.02 * 255
    exposed = _frames(noise_sigma=0.0, exposure_jitter=0.3, white_balance_jitter=0.1)
    ratios = [e.image_hw3.mean(axis=(0, 1)) / c.image_hw3.mean(axis=(0, 1)) for e, c in zip(exposed, clean)]
    assert np.ptp(np.array(ratios)) > 0.02  # gains change between frames and between channels
    for e, c in zip(exposed, clean):
        np.testing.assert_array_equal(e.depth_hw, c.depth_hw)


def test_motion_blur_smears_the_image_but_keeps_the_exact_depth() -> None:
    sharp = _frames(trajectory="rotation", noise_sigma=0.0, exposure_jitter=0.0, white_balance_jitter=0.0)
    blurred = _frames(
        trajectory="rotation",
        noise_sigma=0.0,
        exposure_jitter=0.0,
        white_balance_jitter=0.0,
        motion_blur=1.0,
        motion_blur_samples=5,
    )
    g_sharp = np.abs(np.diff(sharp[2].image_hw3.astype(float), axis=1)).mean()
    g_blur = np.abs(np.diff(blurred[2].image_hw3.astype(float), axis=1)).mean()
    assert g_blur < 0.95 * g_sharp
    np.testing.assert_array_equal(sharp[2].depth_hw, blurred[2].depth_hw)


def test_tracking_loss_nans_the_pose_but_renders_from_the_true_pose() -> None:
    full = _frames(frames=6)
    lost = _frames(frames=6, tracking_loss=((1, 2), (5, 1)))
    for i, (a, b) in enumerate(zip(full, lost, strict=True)):
        if i in (1, 2, 5):
            assert np.all(np.isnan(b.world_T_cam))
        else:
            np.testing.assert_array_equal(a.world_T_cam, b.world_T_cam)
        assert a.image_hw3.tobytes() == b.image_hw3.tobytes()
        assert a.depth_hw.tobytes() == b.depth_hw.tobytes()


def test_outdoor_profile_has_sky_and_far_depth() -> None:
    frames = _frames(profile="outdoor", trajectory="forward", frames=2, width=64, height=48)
    depth = np.stack([f.depth_hw for f in frames])
    assert np.isnan(depth).mean() > 0.02
    assert np.nanmax(depth) > 15.0 and np.nanmax(depth) < 80.0


def test_room_scale_gives_far_walls_and_the_same_objects() -> None:
    """With ``room_scale`` the walls move out (and the default depth range with them); nothing comes nearer.

    Every object lies inside the room of factor 1, which a ray crosses before it meets a moved wall, so a pixel
    keeps its depth unless it saw a wall (or the floor or ceiling past the old walls), and then it is farther.
    """
    config = dataclasses.replace(SMALL, width=80, height=60, seed=1000, frames=6)
    plain = np.stack([f.depth_hw for f in generate_sequence(config)])
    far = np.stack([f.depth_hw for f in generate_sequence(dataclasses.replace(config, room_scale=1.6))])
    assert dataclasses.replace(config, room_scale=1.6).depth_range == (0.3, 16.0)
    assert np.isfinite(plain).all() and np.isfinite(far).all()  # still a closed room: no sky
    assert (far >= plain - 1e-4).all()
    assert (far > 4.0).mean() > (plain > 4.0).mean() + 0.1
    assert 0.1 < np.isclose(far, plain, rtol=1e-6).mean() < 0.9  # the objects (and the floor near the camera)


def test_config_coerces_names_to_enums() -> None:
    config = SyntheticConfig(profile="outdoor", trajectory="sideways", tracking_loss=[[1, 2]])
    assert config.profile is DepthProfile.OUTDOOR and config.trajectory is TrajectoryKind.SIDEWAYS
    assert config.tracking_loss == ((1, 2),)
    assert config.validate() is config
    assert config.depth_range == (1.0, 80.0)


@pytest.mark.parametrize(
    "changes,field",
    [
        ({"frames": 0}, "frames"),
        ({"focal_px": -100.0}, "focal_px"),
        ({"focal_px": float("nan")}, "focal_px"),
        ({"min_depth": 5.0, "max_depth": 5.0}, "depth range"),
        ({"min_depth": 6.0, "max_depth": 2.0}, "depth range"),
        ({"profile": "underwater"}, "profile"),
        ({"trajectory": "spiral"}, "trajectory"),
        ({"width": 0}, "width"),
        ({"width": 32.5}, "width"),
        ({"fps": 0.0}, "fps"),
        ({"noise_sigma": -0.1}, "noise_sigma"),
        ({"motion_blur": 2.0}, "motion_blur"),
        ({"low_texture_fraction": 1.1}, "low_texture_fraction"),
        ({"tracking_loss": ((10, 2),)}, "tracking_loss"),
        ({"tracking_loss": ((1, 0),)}, "tracking_loss"),
        ({"room_scale": 0.9}, "room_scale"),
        ({"room_scale": "1.4"}, "room_scale"),
        ({"room_scale": 1.5, "profile": DepthProfile.OUTDOOR}, "room_scale"),
    ],
)
def test_bad_parameters_are_clear_errors(changes: dict, field: str) -> None:
    config = dataclasses.replace(SMALL, **changes)
    with pytest.raises(DataError, match=field) as info:
        config.validate()
    value = next(iter(changes.values()))
    assert str(value if not isinstance(value, tuple) else value[0][0]) in str(info.value)
    with pytest.raises(DataError):
        next(generate_sequence(config))
