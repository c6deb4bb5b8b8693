"""Keyframe buffer and baseline-based neighbour selection on analytic trajectories."""

import dataclasses
import math
import tracemalloc

import cv2
import numpy as np
import pytest

from maskmvs_ros.errors import ConfigError, GeometryError
from maskmvs_ros.stream.keyframes import (
    AddStatus,
    KeyframeBuffer,
    KeyframeConfig,
    NoNeighbourReason,
    ResetReason,
    pose_distance,
    select_neighbours,
)
from maskmvs_ros.types import PosedImage, SequenceFrame

FPS = 30
NS_PER_FRAME = 1_000_000_000 // FPS
H, W = 48, 64
K_33 = np.array([[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]])  # about 56 x 44 deg field of view


def pose(xyz=(0.0, 0.0, 0.0), rotvec=(0.0, 0.0, 0.0)) -> np.ndarray:
    world_T_cam = np.eye(4)
    world_T_cam[:3, :3] = cv2.Rodrigues(np.asarray(rotvec, dtype=np.float64))[0]
    world_T_cam[:3, 3] = xyz
    return world_T_cam


def frame(index: int, world_T_cam: np.ndarray, image_hw3: np.ndarray | None = None) -> PosedImage:
    image_hw3 = np.zeros((H, W, 3), np.uint8) if image_hw3 is None else image_hw3
    return PosedImage(image_hw3, K_33, world_T_cam, index * NS_PER_FRAME)


def sideways(index: int, step_m: float = 0.01) -> np.ndarray:
    """Camera sliding right (optical +x) at step_m per frame, looking along +z."""
    return pose((index * step_m, 0.0, 0.0))


def test_pose_distance_hand_values():
    assert pose_distance(pose(), pose((0.3, 0.4, 0.0))) == pytest.approx(0.5)
    theta = 0.3
    rotation_only = pose(rotvec=(0.0, theta, 0.0))
    assert pose_distance(pose(), rotation_only) == pytest.approx(math.sqrt(4.0 / 3.0 * (1.0 - math.cos(theta))))
    a, b = pose((1.0, 2.0, 3.0), (0.1, 0.2, 0.3)), pose((1.1, 2.0, 2.9), (0.1, 0.25, 0.3))
    relative = np.linalg.inv(a) @ b
    assert pose_distance(relative) == pytest.approx(pose_distance(a, b))
    world = pose((5.0, -1.0, 0.0), (0.0, 1.0, 0.5))
    assert pose_distance(world @ a, world @ b) == pytest.approx(pose_distance(a, b))  # frame-invariant
    assert pose_distance(a, a) == 0.0


def test_keyframe_when_distance_exceeds_min_distance():
    buffer = KeyframeBuffer(KeyframeConfig(keyframe_min_distance=0.1))
    results = [buffer.add(frame(i, sideways(i, step_m=0.0095))) for i in range(60)]
    keyframe_indices = [i for i, r in enumerate(results) if r.is_keyframe]
    assert keyframe_indices == [0, 11, 22, 33, 44, 55]  # 10 steps = 0.095 m, 11 steps = 0.1045 m
    assert results[5].status is AddStatus.NOT_KEYFRAME and results[5].distance == pytest.approx(0.0475)
    assert len(buffer) == 6 and buffer.resets == 0


def test_picks_neighbours_with_baselines_near_the_optimum():
    config = KeyframeConfig(keyframe_min_distance=0.02, optimal_baseline=0.15)
    buffer = KeyframeBuffer(config)
    for i in range(100):
        buffer.add(frame(i, sideways(i)))
    reference = sideways(100)
    selection = buffer.select(reference, 100 * NS_PER_FRAME, n=2, median_depth_m=2.0)
    assert selection.reason is None and len(selection.neighbours) == 2
    baselines = [float(np.linalg.norm(n.world_T_cam[:3, 3] - reference[:3, 3])) for n in selection.neighbours]
    assert all(abs(b - 0.15) <= 0.03 for b in baselines), baselines  # keyframes are 0.03 m apart
    assert selection.penalties == sorted(selection.penalties)
    assert selection.rejected.get(NoNeighbourReason.TOO_CLOSE, 0) >= 1  # the nearest keyframes


def test_picks_none_under_pure_rotation_and_says_so():
    buffer = KeyframeBuffer(KeyframeConfig())
    for i in range(90):  # 30 deg/s yaw about the optical y axis, fixed centre
        result = buffer.add(frame(i, pose(rotvec=(0.0, math.radians(i), 0.0))))
        assert result.reset is None
    assert len(buffer) >= 5
    selection = buffer.select(pose(rotvec=(0.0, math.radians(90), 0.0)), 90 * NS_PER_FRAME, n=2, median_depth_m=2.0)
    assert selection.neighbours == [] and selection.reason is NoNeighbourReason.TOO_CLOSE
    assert selection.rejected[NoNeighbourReason.TOO_CLOSE] == len(buffer)


def test_resets_on_nan_pose():
    buffer = KeyframeBuffer(KeyframeConfig())
    for i in range(30):
        buffer.add(frame(i, sideways(i)))
    assert len(buffer) > 1
    result = buffer.add(frame(30, np.full((4, 4), np.nan)))
    assert result.status is AddStatus.REJECTED_NONFINITE and result.reset is ResetReason.NONFINITE_POSE
    assert len(buffer) == 0 and buffer.resets == 1
    again = buffer.add(frame(31, np.full((4, 4), np.nan)))  # still lost: nothing more to reset
    assert again.reset is None and buffer.resets == 1
    assert buffer.add(frame(32, sideways(32))).status is AddStatus.KEYFRAME
    assert buffer.select(sideways(33), 33 * NS_PER_FRAME, n=2).reason is NoNeighbourReason.TOO_CLOSE


def test_resets_on_time_gap():
    buffer = KeyframeBuffer(KeyframeConfig(max_gap_s=1.0))
    for i in range(30):
        buffer.add(frame(i, sideways(i)))
    result = buffer.add(frame(29 + 2 * FPS, sideways(30)))  # two seconds later
    assert result.reset is ResetReason.GAP and result.is_keyframe
    assert len(buffer) == 1 and buffer.resets == 1


def test_resets_on_jump():
    buffer = KeyframeBuffer(KeyframeConfig(max_speed_m_s=5.0))
    for i in range(10):
        buffer.add(frame(i, sideways(i)))
    result = buffer.add(frame(10, sideways(10) @ pose((3.0, 0.0, 0.0))))  # 3 m in one frame
    assert result.reset is ResetReason.JUMP and len(buffer) == 1 and buffer.resets == 1
    spun = sideways(12) @ pose(rotvec=(0.0, math.radians(60), 0.0))  # 60 deg in 1/30 s
    assert buffer.add(frame(11, sideways(11) @ pose((3.0, 0.0, 0.0)))).reset is None
    assert buffer.add(frame(12, spun @ pose((3.0, 0.0, 0.0)))).reset is ResetReason.JUMP


def test_out_of_order_frames_are_rejected_without_reset():
    buffer = KeyframeBuffer(KeyframeConfig())
    buffer.add(frame(5, sideways(5)))
    assert buffer.add(frame(4, sideways(4))).status is AddStatus.REJECTED_OUT_OF_ORDER
    assert buffer.add(frame(5, sideways(5))).status is AddStatus.REJECTED_OUT_OF_ORDER
    assert buffer.resets == 0 and len(buffer) == 1


def test_memory_stays_bounded_over_ten_thousand_frames():
    config = KeyframeConfig(max_keyframes=30, keyframe_min_distance=0.05)
    buffer = KeyframeBuffer(config)
    payload_bytes = H * W * 3
    tracemalloc.start()
    try:
        for i in range(1000):
            buffer.add(frame(i, sideways(i, step_m=0.06), np.full((H, W, 3), i % 256, np.uint8)))
        settled, _ = tracemalloc.get_traced_memory()
        for i in range(1000, 10_000):
            buffer.add(frame(i, sideways(i, step_m=0.06), np.full((H, W, 3), i % 256, np.uint8)))
        final, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(buffer) == 30
    assert sum(kf.image_hw3.nbytes for kf in buffer.keyframes) == 30 * payload_bytes
    assert buffer.keyframes[-1].stamp_ns == 9999 * NS_PER_FRAME  # the newest are kept
    assert final - settled < 5 * payload_bytes, (settled, final)


def _candidates(*world_T_cams):
    return [frame(i, world_T_cam) for i, world_T_cam in enumerate(world_T_cams)]


@pytest.mark.parametrize(
    ("candidate", "stamp_offset_s", "depth_m", "reason"),
    [
        (pose((0.15, 0.0, 0.0)), 0.0, 2.0, None),
        (pose((0.8, 0.0, 0.0)), 0.0, 2.0, NoNeighbourReason.TOO_FAR),
        (pose((0.15, 0.0, 0.0), (0.0, math.radians(40), 0.0)), 0.0, 2.0, NoNeighbourReason.ROTATION),
        (pose((0.15, 0.0, 0.0)), 25.0, 2.0, NoNeighbourReason.TOO_OLD),
        (pose((0.15, 0.0, 0.0), (0.0, math.radians(29), 0.0)), 0.0, 2.0, NoNeighbourReason.NO_OVERLAP),
        (pose((0.0, 0.0, 0.3)), 0.0, 0.2, NoNeighbourReason.NO_OVERLAP),  # the point lies behind it
        (pose((0.01, 0.0, 0.0)), 0.0, 2.0, NoNeighbourReason.TOO_CLOSE),
    ],
)
def test_every_rejection_reason(candidate, stamp_offset_s, depth_m, reason):
    reference_stamp = int(30e9)
    cand = PosedImage(np.zeros((H, W, 3), np.uint8), K_33, candidate, reference_stamp - int(stamp_offset_s * 1e9) - 1)
    selection = select_neighbours(pose(), reference_stamp, [cand], n=1, median_depth_m=depth_m)
    if reason is None:
        assert selection.indices == [0] and selection.reason is None and selection.rejected == {}
        return
    assert selection.neighbours == [] and selection.reason is reason and selection.rejected == {reason: 1}


def test_depth_relative_baselines_follow_the_median_depth():
    # A bin at 0.4 m: with metric limits the 3 cm keyframe spacing is too short for min_baseline 0.05 m;
    # with the limits given at 2 m they shrink by 0.2 (min 1 cm, optimum 3 cm), and so does the keyframe distance.
    metric = KeyframeConfig(keyframe_min_distance=0.02, optimal_baseline=0.15, min_baseline=0.05, max_baseline=0.5)
    relative = dataclasses.replace(metric, baseline_depth_m=2.0)
    scaled = relative.at_depth(0.4)
    assert (scaled.min_baseline, scaled.optimal_baseline, scaled.max_baseline) == pytest.approx((0.01, 0.03, 0.1))
    assert scaled.keyframe_min_distance == pytest.approx(0.004)
    assert relative.at_depth(None) is relative and metric.at_depth(0.4) is metric
    assert relative.at_depth(1e-6).min_baseline == pytest.approx(0.05 * 0.05)  # clamped factor
    candidates = _candidates(*(pose((0.006 * i, 0.0, 0.0)) for i in range(1, 9)))  # 6-48 mm from the reference
    assert select_neighbours(pose(), int(1e9), candidates, n=2, median_depth_m=0.4, config=metric).reason is (
        NoNeighbourReason.TOO_CLOSE
    )
    selection = select_neighbours(pose(), int(1e9), candidates, n=2, median_depth_m=0.4, config=relative)
    assert selection.indices[0] == 4 and set(selection.indices) < {3, 4, 5}, selection.indices  # 30 mm, then 24 or 36
    buffer = KeyframeBuffer(relative)
    buffer.select(pose(), 0, n=1, median_depth_m=0.4)  # the buffer keys its keyframe distance to this depth
    added = [buffer.add(frame(i, sideways(i, step_m=0.003))).is_keyframe for i in range(5)]
    assert added == [True, False, True, False, True]  # 4 mm apart at 0.4 m (20 mm at 2 m)


def test_empty_buffer_and_reference_itself():
    buffer = KeyframeBuffer()
    assert buffer.select(pose(), 0, n=2).reason is NoNeighbourReason.EMPTY
    buffer.add(frame(0, pose()))
    assert buffer.select(pose(), 0, n=2).reason is NoNeighbourReason.EMPTY  # only the reference itself


def test_prefers_candidates_that_see_the_reference_centre():
    looking_away = pose((0.15, 0.0, 0.0), (0.0, math.radians(29), 0.0))  # centre point leaves its image
    # same baseline and rotation: the reference centre lands 4.5 px off-centre in both, which is
    # further from the centre, relative to the half-size, in the shorter (vertical) image axis
    above = pose((0.0, 0.15, 0.0))
    beside = pose((0.15, 0.0, 0.0))
    selection = select_neighbours(pose(), int(1e9), _candidates(looking_away, above, beside), n=3, median_depth_m=2.0)
    assert selection.indices == [2, 1] and selection.penalties[0] < selection.penalties[1]
    assert selection.rejected == {NoNeighbourReason.NO_OVERLAP: 1}


def test_select_neighbours_works_on_sequence_frames_for_training():
    frames = [SequenceFrame(i * NS_PER_FRAME, np.zeros((H, W, 3), np.uint8), K_33, sideways(i, 0.05)) for i in range(8)]
    selection = select_neighbours(frames[4].world_T_cam, frames[4].stamp_ns, frames, n=2, median_depth_m=2.0)
    assert sorted(selection.indices) == [1, 7] and selection.reason is None  # both at 0.15 m


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"min_baseline": 0.5, "max_baseline": 0.5}, "min_baseline=0.5 must be < max_baseline=0.5"),
        ({"max_keyframes": 0}, "max_keyframes=0"),
        ({"keyframe_min_distance": -0.1}, "keyframe_min_distance=-0.1"),
        ({"max_age_s": 0.0}, "max_age_s=0.0"),
        ({"optimal_baseline": 0.01}, "optimal_baseline=0.01"),
        ({"max_rotation_deg": float("nan")}, "max_rotation_deg=nan"),
    ],
)
def test_config_validation(overrides, fragment):
    with pytest.raises(ConfigError, match="KeyframeConfig") as info:
        KeyframeBuffer(KeyframeConfig(**overrides))
    assert fragment in str(info.value)


def test_non_finite_reference_is_an_error():
    with pytest.raises(GeometryError, match="world_T_ref"):
        KeyframeBuffer().select(np.full((4, 4), np.nan), 0, n=1)
