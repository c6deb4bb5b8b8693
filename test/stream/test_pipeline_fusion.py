"""The pipeline's temporal fusion: on by default, off with ``fusion_frames: 0``, emptied by keyframe resets.

A job prepared before a reset joins neither the new chain's fusion nor its adaptive planes.

Real frames (a rendered synthetic scan) through the real pipeline with the classical plane sweep.
"""

from __future__ import annotations

import numpy as np
import pytest

from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.stream.params import validate_params
from maskmvs_ros.stream.pipeline import DepthPipeline, Job
from maskmvs_ros.types import SequenceFrame

FAST = {
    "method": "planesweep",
    "device": "cpu",
    "threads": 1,
    "network_height": 48,
    "network_width": 64,
    "num_planes": 12,
    "min_baseline_m": 0.05,
}


@pytest.fixture(scope="module")
def frames() -> list[SequenceFrame]:
    """A textured sideways scan, 128x96 px at 10 Hz."""
    cfg = SyntheticConfig(width=128, height=96, frames=12, seed=3, trajectory="sideways", low_texture_fraction=0.0)
    return list(generate_sequence(cfg))


def _jobs(pipeline: DepthPipeline, frames: list[SequenceFrame]):
    for f in frames:
        pipeline.add_pose(f.stamp_ns, f.world_T_cam)
        job = pipeline.prepare(f.stamp_ns, f.image_hw3, f.K_33)
        if isinstance(job, Job):
            yield job


def _stale_job(pipeline: DepthPipeline, f: SequenceFrame) -> Job:
    """``f``'s job, prepared before tracking is lost (a keyframe reset) and not yet run."""
    pipeline.add_pose(f.stamp_ns, f.world_T_cam)
    stale = pipeline.prepare(f.stamp_ns, f.image_hw3, f.K_33)
    assert isinstance(stale, Job)
    pipeline.add_pose(f.stamp_ns + 1, np.full((4, 4), np.nan))  # tracking lost before the job runs
    return stale


def test_fusion_is_on_by_default_and_averages_the_published_depth(frames) -> None:
    fused = DepthPipeline(validate_params(FAST))
    raw = DepthPipeline(validate_params({**FAST, "fusion_frames": 0}))
    assert raw.fusion is None and fused.fusion is not None and fused.fusion.frames == 8
    differs = 0
    for job_f, job_r in zip(_jobs(fused, frames), _jobs(raw, frames)):
        out_f, out_r = fused.run(job_f), raw.run(job_r)
        np.testing.assert_array_equal(out_f.result.depth_hw, out_r.result.depth_hw)  # the same estimates
        np.testing.assert_array_equal(out_r.dense_depth_hw, out_r.result.depth_hw)  # off: published as estimated
        differs += not np.array_equal(out_f.dense_depth_hw, out_f.result.depth_hw)
    assert len(fused.fusion) >= 4 and differs >= 3  # every frame after the first averages some pixels


def test_a_keyframe_reset_empties_the_fusion_and_a_job_from_before_it_is_not_fused(frames) -> None:
    pipeline = DepthPipeline(validate_params(FAST))
    jobs = _jobs(pipeline, frames[:8])
    for job in jobs:
        pipeline.run(job)
    assert pipeline.fusion is not None and len(pipeline.fusion) >= 3
    out = pipeline.run(_stale_job(pipeline, frames[8]))
    assert len(pipeline.fusion) == 0  # emptied, and the stale job's estimate not kept
    np.testing.assert_array_equal(out.dense_depth_hw, out.result.depth_hw)


def test_a_job_from_before_a_reset_does_not_seed_the_new_chains_adaptive_planes(frames) -> None:
    pipeline = DepthPipeline(validate_params({**FAST, "planes": "adaptive", "min_baseline_m": 0.02}))  # the scan slows
    initial = pipeline.estimator.planes_m.copy()
    for job in _jobs(pipeline, frames[:5]):
        pipeline.run(job)
    assert not np.array_equal(pipeline.estimator.planes_m, initial)  # they followed the estimates
    stale = _stale_job(pipeline, frames[5])
    out = pipeline.run(stale)
    np.testing.assert_array_equal(out.result.planes_m, initial)  # estimated on the restarted planes
    np.testing.assert_array_equal(pipeline.estimator.planes_m, initial)  # and it did not move them
    fresh = list(_jobs(pipeline, frames[6:]))
    assert fresh and all(job.resets == stale.resets + 1 for job in fresh)
    pipeline.run(fresh[0])
    assert not np.array_equal(pipeline.estimator.planes_m, initial)  # the new chain's own estimates do
