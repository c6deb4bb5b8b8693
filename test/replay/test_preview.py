"""Preview PNGs: which frames are kept, strips with and without GT, contact sheet, error plot."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from maskmvs_ros.errors import ConfigError
from maskmvs_ros.replay.harness import ReplayHarness, ReplayOptions
from maskmvs_ros.replay.preview import (
    PreviewCollector,
    colourise,
    depth_range_m,
    write_contact_sheet,
    write_preview,
    write_strip,
)
from maskmvs_ros.replay.report import MetricsCollector


@pytest.fixture(scope="module")
def collected(seq_bag, tmp_path_factory):
    from replay_helpers import FAST

    from maskmvs_ros.stream.params import validate_params

    every_other, metrics = PreviewCollector(every=2, max_frames=2), MetricsCollector()
    outcomes = []
    ReplayHarness(validate_params(FAST), ReplayOptions(gt_depth_topic="/camera/depth_gt")).run(
        seq_bag, tmp_path_factory.mktemp("prev") / "out", [every_other, metrics, outcomes.append]
    )
    return every_other, metrics, outcomes


def test_collector_keeps_every_kth_published_frame_up_to_max(collected) -> None:
    every_other, _, outcomes = collected
    published = [o.index for o in outcomes if o.published]
    assert [f.index for f in every_other.frames] == published[::2][:2]
    f = every_other.frames[0]
    assert f.image_hw3.shape == (64, 80, 3) and f.depth_hw.shape == f.gt_hw.shape == (32, 40)
    with pytest.raises(ConfigError, match="every=-1"):
        PreviewCollector(every=-1)


def test_automatic_spread_keeps_at_most_max_evenly(collected) -> None:
    published = [o for o in collected[2] if o.published]
    auto = PreviewCollector(every=0, max_frames=3)
    for outcome in published * 3:  # 3x the run: still at most 3 frames, spread evenly
        auto(outcome)
    positions = [k for k in range(3 * len(published)) if k % auto.every == 0]
    assert 2 <= len(auto.frames) <= 3 and auto.every >= 2
    assert [f.index for f in auto.frames] == [(published * 3)[k].index for k in positions]


@pytest.mark.timeout(60)
def test_automatic_spread_of_one_frame_keeps_the_first(collected) -> None:
    published = [o for o in collected[2] if o.published]
    single = PreviewCollector(every=0, max_frames=1)  # this once looped for ever: one frame cannot be thinned
    for outcome in published:
        single(outcome)
    assert [f.index for f in single.frames] == [published[0].index]


def test_write_preview_files(collected, tmp_path) -> None:
    every_other, metrics, _ = collected
    written = write_preview(tmp_path, every_other, metrics.curve(), "planesweep", max_strips=1)
    names = sorted(p.name for p in written)
    first = every_other.frames[0].index
    assert names == sorted(["contact_sheet.png", "error_vs_depth.png", f"frame_{first:06d}.png"])
    for path in written:
        image = cv2.imread(str(path))
        assert image is not None and image.shape[0] > 100 and image.shape[1] > 200, path
        assert image.std() > 10, f"{path.name} looks blank"


def test_strip_has_four_panels_with_gt_and_three_without(collected, tmp_path) -> None:
    frame = collected[0].frames[0]
    with_gt = cv2.imread(str(write_strip(tmp_path / "a.png", frame, 0.5, 5.0)))
    without = cv2.imread(
        str(write_strip(tmp_path / "b.png", type(frame)(**{**frame.__dict__, "gt_hw": None}), 0.5, 5.0))
    )
    assert with_gt.shape[1] == pytest.approx(4 / 3 * without.shape[1], rel=0.02)


def test_contact_sheet_grid_grows_with_frames(collected, tmp_path) -> None:
    frame = collected[0].frames[0]
    one = cv2.imread(str(write_contact_sheet(tmp_path / "1.png", [frame], 0.5, 5.0)))
    nine = cv2.imread(str(write_contact_sheet(tmp_path / "9.png", [frame] * 9, 0.5, 5.0)))
    assert nine.shape[0] > 2 * one.shape[0]  # 3 rows of tiles instead of 1


def test_colourise_and_depth_range() -> None:
    depth = np.array([[0.5, 5.0], [np.nan, 100.0]], np.float32)
    rgb = colourise(depth, 0.5, 5.0)
    assert rgb.dtype == np.uint8 and rgb.shape == (2, 2, 3)
    assert rgb[1, 0].tolist() == [0, 0, 0]  # NaN is black
    assert rgb[1, 1].tolist() == rgb[0, 1].tolist()  # clipped at vmax
    assert rgb[0, 0].tolist() != rgb[0, 1].tolist()
    assert depth_range_m([]) == (0.5, 10.0)
