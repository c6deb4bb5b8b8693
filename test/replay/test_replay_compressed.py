"""Replay of compressed bags: a JPEG (q90) image topic and compressedDepth ground truth, at 640x480."""

from __future__ import annotations

import numpy as np
import pytest
from replay_helpers import FAST, depth_by_stamp, frame_messages, read_rosbags, write_rosbag2

from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.replay import ReplayHarness, ReplayOptions
from maskmvs_ros.stream.params import validate_params


@pytest.fixture(scope="module")
def vga_frames():
    cfg = SyntheticConfig(
        width=640, height=480, frames=10, seed=3, trajectory="sideways", fps=10.0, low_texture_fraction=0.0
    )
    return list(generate_sequence(cfg))


def _replay(src, out):
    params = validate_params({**FAST, "network_height": 120, "network_width": 160, "num_planes": 16})
    outcomes = []
    ReplayHarness(params, ReplayOptions(gt_depth_topic="/camera/depth_gt")).run(src, out, [outcomes.append])
    return depth_by_stamp(read_rosbags(out)), {o.stamp_ns: o for o in outcomes}


def test_jpeg_bag_replays_like_the_raw_bag(vga_frames, tmp_path) -> None:
    raw_bag = write_rosbag2(tmp_path / "raw", frame_messages(vga_frames), "mcap")
    jpeg_bag = write_rosbag2(tmp_path / "jpeg", frame_messages(vga_frames, compressed=True), "mcap")
    raw, raw_outcomes = _replay(raw_bag, tmp_path / "raw_out")
    jpeg, jpeg_outcomes = _replay(jpeg_bag, tmp_path / "jpeg_out")
    assert len(raw) >= 5 and set(jpeg) == set(raw)
    rel_diff = []
    for stamp, depth in raw.items():
        assert jpeg[stamp].shape == depth.shape == (120, 160)
        both = np.isfinite(depth) & np.isfinite(jpeg[stamp])
        assert both.mean() > 0.95
        rel_diff.append(np.median(np.abs(jpeg[stamp][both] - depth[both]) / depth[both]))
        # compressedDepth ground truth (16-bit mm PNG) decodes to the raw 32FC1 ground truth within 0.5 mm
        gt_raw, gt_png = raw_outcomes[stamp].gt_depth_hw, jpeg_outcomes[stamp].gt_depth_hw
        assert gt_png.shape == (480, 640)
        np.testing.assert_allclose(gt_png, gt_raw, atol=5e-4, equal_nan=True)
    print(f"JPEG q90 vs raw: median relative depth difference per frame {[round(float(d), 4) for d in rel_diff]}")
    assert max(rel_diff) < 0.01, rel_diff  # JPEG tolerance (measured 0.1-0.25 %): the same planes win
