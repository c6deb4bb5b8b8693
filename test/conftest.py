"""Test-wide settings: DDS stays on this machine on the shipped Fast DDS profile, paths to the shared data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# Every test that starts rclpy discovers on localhost only, in its own domain.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "74")

REPO = Path(__file__).resolve().parents[1]
LARGE_IMAGES_PROFILE = REPO / "config" / "fastdds_large_images.xml"
# Every process of the tests (this one, the nodes and publishers it starts) on the shipped Fast DDS profile,
# as the README says for 640x480 raw images (a 32 MB shared-memory segment instead of 512 KB). Fast DDS reads
# it once per process, when the first participant is made, so it is set here, before any test runs: a
# monkeypatch in one test is too late when an earlier test of the same process made a participant (a `make
# soak` once ran its soak's publisher on the default segment that way, and DDS delivered every image 1 s late).
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(LARGE_IMAGES_PROFILE))
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root."""
    return REPO


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data``; tests that need it skip only if it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA}")
    return SHARED_DATA
