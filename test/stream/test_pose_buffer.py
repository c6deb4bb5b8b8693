"""Pose association: interpolation, nearest pose, refusals, disorder, tracking loss."""

import cv2
import numpy as np
import pytest

from maskmvs_ros.errors import ConfigError, GeometryError
from maskmvs_ros.stream.pose_buffer import (
    LookupMethod,
    PoseAddStatus,
    PoseBuffer,
    PoseBufferConfig,
    PoseRefusal,
    interpolate_pose,
    is_jump,
)

MS = 1_000_000
VELOCITY_M_S = np.array([0.3, -0.1, 0.2])
OMEGA_RAD_S = np.array([0.2, 0.5, -0.3])  # constant angular velocity about a fixed axis


def analytic_pose(t_s: float) -> np.ndarray:
    """world_T_cam of a camera moving with constant linear and angular velocity."""
    world_T_cam = np.eye(4)
    world_T_cam[:3, :3] = cv2.Rodrigues(OMEGA_RAD_S * t_s)[0]
    world_T_cam[:3, 3] = np.array([1.0, 2.0, 0.5]) + VELOCITY_M_S * t_s
    return world_T_cam


def filled(stamps_ms, **config) -> PoseBuffer:
    buffer = PoseBuffer(PoseBufferConfig(**config))
    for stamp in stamps_ms:
        buffer.add(stamp * MS, analytic_pose(stamp / 1e3))
    return buffer


def test_interpolation_at_mid_stamps_matches_the_analytic_pose():
    buffer = filled(range(0, 1000, 30), max_pose_dt_s=0.05)
    for query_ms in (15.0, 44.0, 500.5, 511.0, 959.9):
        result = buffer.lookup(int(query_ms * MS))
        assert result.ok and result.method is LookupMethod.INTERPOLATED and result.refusal is None
        np.testing.assert_allclose(result.world_T_cam, analytic_pose(query_ms / 1e3), atol=1e-12)


def test_interpolate_pose_end_points_and_slerp_midpoint():
    a, b = analytic_pose(0.0), analytic_pose(2.0)
    np.testing.assert_allclose(interpolate_pose(a, b, 0.0), a, atol=1e-12)
    np.testing.assert_allclose(interpolate_pose(a, b, 1.0), b, atol=1e-12)
    np.testing.assert_allclose(interpolate_pose(a, b, 0.5), analytic_pose(1.0), atol=1e-12)


def test_exact_stamp_returns_the_stored_pose():
    buffer = filled([0, 30, 60])
    result = buffer.lookup(30 * MS)
    assert result.method is LookupMethod.EXACT
    np.testing.assert_array_equal(result.world_T_cam, analytic_pose(0.03))


def test_nearest_pose_when_no_bracket_within_max_dt():
    buffer = filled([0, 30, 200], max_pose_dt_s=0.05)
    after_newest = buffer.lookup(240 * MS)
    assert after_newest.method is LookupMethod.NEAREST
    np.testing.assert_array_equal(after_newest.world_T_cam, analytic_pose(0.2))
    before_oldest = buffer.lookup(-40 * MS)
    assert before_oldest.method is LookupMethod.NEAREST
    np.testing.assert_array_equal(before_oldest.world_T_cam, analytic_pose(0.0))
    one_side_close = buffer.lookup(70 * MS)  # 40 ms after 30, 130 ms before 200
    assert one_side_close.method is LookupMethod.NEAREST
    np.testing.assert_array_equal(one_side_close.world_T_cam, analytic_pose(0.03))


@pytest.mark.parametrize(
    ("query_ms", "refusal"),
    [(-51, PoseRefusal.TOO_OLD), (1051, PoseRefusal.TOO_NEW), (500, PoseRefusal.GAP)],
)
def test_refusals(query_ms, refusal):
    buffer = filled([0, 1000], max_pose_dt_s=0.05)
    result = buffer.lookup(query_ms * MS)
    assert not result.ok and result.world_T_cam is None and result.refusal is refusal and result.method is None


def test_empty_buffer_refuses():
    assert PoseBuffer().lookup(0).refusal is PoseRefusal.EMPTY


def test_out_of_order_and_duplicate_stamps():
    stamps = list(range(0, 600, 20))
    shuffled = list(np.random.default_rng(1).permutation(stamps))
    buffer = PoseBuffer(PoseBufferConfig(max_pose_dt_s=0.05))
    statuses = [buffer.add(int(s) * MS, analytic_pose(s / 1e3)) for s in shuffled]
    assert PoseAddStatus.OUT_OF_ORDER in statuses and len(buffer) == len(stamps)
    assert buffer.tracking_losses == 0
    reference = filled(stamps, max_pose_dt_s=0.05)
    for query_ms in (10, 95, 333, 590):
        np.testing.assert_allclose(
            buffer.lookup(query_ms * MS).world_T_cam, reference.lookup(query_ms * MS).world_T_cam, atol=1e-12
        )
    replacement = analytic_pose(0.0)
    assert buffer.add(100 * MS, replacement) is PoseAddStatus.DUPLICATE
    assert len(buffer) == len(stamps)
    np.testing.assert_array_equal(buffer.lookup(100 * MS).world_T_cam, replacement)


def test_translation_jump_marks_tracking_lost_and_blocks_interpolation():
    buffer = filled([0, 20, 40], max_pose_dt_s=0.05, max_speed_m_s=5.0)
    teleported = analytic_pose(0.06)
    teleported[:3, 3] += [10.0, 0.0, 0.0]  # 10 m in 20 ms
    assert buffer.add(60 * MS, teleported) is PoseAddStatus.JUMP
    assert buffer.tracking_losses == 1
    between = buffer.lookup(50 * MS)  # both sides within 50 ms, but a barrier separates them
    assert between.method is LookupMethod.NEAREST
    np.testing.assert_array_equal(between.world_T_cam, analytic_pose(0.04))
    after = buffer.lookup(70 * MS)
    assert after.method is LookupMethod.NEAREST
    np.testing.assert_array_equal(after.world_T_cam, teleported)


def test_rotation_jump_and_out_of_order_jump():
    buffer = filled([0, 100], max_pose_dt_s=0.2, max_speed_deg_s=90.0)
    spun = analytic_pose(0.05)
    spun[:3, :3] = spun[:3, :3] @ cv2.Rodrigues(np.array([0.0, 0.0, np.pi / 2]))[0]  # 90 deg in 50 ms
    assert buffer.add(50 * MS, spun) is PoseAddStatus.JUMP
    assert buffer.tracking_losses == 1
    for query_ms in (25, 75):  # neither side may be interpolated with the spun pose
        assert buffer.lookup(query_ms * MS).method is LookupMethod.NEAREST


def test_non_finite_pose_is_reported_not_stored_and_marks_tracking_lost():
    buffer = filled([0, 20, 60], max_pose_dt_s=0.05)
    lost = np.full((4, 4), np.nan)
    assert buffer.add(40 * MS, lost) is PoseAddStatus.NONFINITE
    assert len(buffer) == 3 and buffer.tracking_losses == 1
    assert buffer.lookup(40 * MS).refusal is PoseRefusal.TRACKING_LOST
    assert buffer.lookup(30 * MS).method is LookupMethod.NEAREST  # only the pose at 20 ms
    np.testing.assert_array_equal(buffer.lookup(30 * MS).world_T_cam, analytic_pose(0.02))
    buffer.add(200 * MS, lost)
    assert buffer.lookup(230 * MS).refusal is PoseRefusal.TRACKING_LOST


def test_buffer_is_bounded_and_forgets_the_oldest():
    buffer = filled(range(0, 5000 * 10, 10), max_poses=100, max_pose_dt_s=0.02)
    assert len(buffer) == 100
    assert buffer.newest_stamp_ns == 49_990 * MS
    assert buffer.lookup(0).refusal is PoseRefusal.TOO_OLD


def test_is_jump_floors_the_time_step():
    a, b = analytic_pose(0.0), analytic_pose(0.0)
    b[:3, 3] += [0.01, 0.0, 0.0]  # 1 cm
    assert is_jump(a, b, 1e-3, 5.0, 360.0)  # 10 m/s over 1 ms
    assert not is_jump(a, b, 1e-3, 5.0, 360.0, min_dt_s=0.01)  # 1 m/s over the 10 ms floor


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_poses", 1),
        ("max_pose_dt_s", 0.0),
        ("max_speed_m_s", -1.0),
        ("max_speed_deg_s", float("nan")),
        ("min_speed_dt_s", -0.1),
    ],
)
def test_config_validation_names_field_and_value(field, value):
    with pytest.raises(ConfigError, match=f"PoseBufferConfig.{field}={value}"):
        PoseBufferConfig(**{field: value}).validate()


def test_bad_pose_shape():
    with pytest.raises(GeometryError, match=r"shape=\(3, 3\)"):
        PoseBuffer().add(0, np.eye(3))
