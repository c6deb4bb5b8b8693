"""Fixtures of the replay tests: a small synthetic sequence, its bag, fast parameters."""

from __future__ import annotations

from pathlib import Path

import pytest
from replay_helpers import FAST, sequence

from maskmvs_ros.bag import write_sequence_bag
from maskmvs_ros.stream.params import NodeParams, validate_params
from maskmvs_ros.types import SequenceFrame


@pytest.fixture(scope="session")
def frames() -> tuple[SequenceFrame, ...]:
    """Ten 80x64 synthetic frames with exact depth."""
    return sequence()


@pytest.fixture
def params() -> NodeParams:
    """Planesweep at 40x32 px, one thread."""
    return validate_params(FAST)


@pytest.fixture(scope="session")
def seq_bag(tmp_path_factory: pytest.TempPathFactory, frames) -> Path:
    """The frames as a sequence bag (image_raw, camera_info, pose, depth_gt under /camera). Read-only."""
    path = tmp_path_factory.mktemp("bags") / "seq"
    write_sequence_bag(path, frames)
    return path
