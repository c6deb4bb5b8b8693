"""Fixtures of the bag tests: small analytic posed RGB-D sequences."""

from __future__ import annotations

import numpy as np
import pytest

from maskmvs_ros.types import SequenceFrame

H, W = 32, 40
STAMP0_NS = 1_700_000_000_123_456_789
PERIOD_NS = 33_333_333


def make_frames(n: int = 4, nan_pose_index: int | None = 2, depth: bool = True) -> list[SequenceFrame]:
    """``n`` frames of H x W: a gradient image, a depth plane with a NaN hole, poses
    translating along x and yawing; frame ``nan_pose_index`` has a NaN pose.
    """
    frames = []
    yy, xx = np.mgrid[0:H, 0:W]
    for i in range(n):
        channels = [xx * 6 + i, yy * 7, (xx + yy + 10 * i) % 256]
        image_hw3 = np.stack(channels, axis=-1).astype(np.uint8)
        depth_hw = (1.0 + 0.01 * xx + 0.1 * i).astype(np.float32)
        depth_hw[3:6, 4:9] = np.nan
        angle = 0.1 * i
        world_T_cam = np.eye(4)
        world_T_cam[:3, :3] = [
            [np.cos(angle), -np.sin(angle), 0.0],
            [np.sin(angle), np.cos(angle), 0.0],
            [0.0, 0.0, 1.0],
        ]
        world_T_cam[:3, 3] = [0.25 * i, -0.5, 1.5]
        if i == nan_pose_index:
            world_T_cam = np.full((4, 4), np.nan)
        K_33 = np.array([[30.0 + i, 0.0, 19.5], [0.0, 31.0, 15.5], [0.0, 0.0, 1.0]])
        frames.append(
            SequenceFrame(
                stamp_ns=STAMP0_NS + i * PERIOD_NS,
                image_hw3=image_hw3,
                K_33=K_33,
                world_T_cam=world_T_cam,
                depth_hw=depth_hw if depth else None,
            )
        )
    return frames


@pytest.fixture
def frames() -> list[SequenceFrame]:
    """Four 32x40 frames; frame 2 has a NaN pose."""
    return make_frames()


@pytest.fixture
def frame_factory():
    """The :func:`make_frames` function, for tests that need other sequences."""
    return make_frames
