"""maskmvs_node over real DDS: headers, metric accuracy, published K, points, clean shutdown."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from maskmvs_ros.core.geometry.poses import scale_intrinsics
from maskmvs_ros.core.metrics import compute_metrics

DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own domain (the Makefile or the caller sets it)


def _play_and_collect(harness, node, frames, rate_hz=10.0, order=("image", "info", "pose")):
    harness.wait_for_node(node)
    stamps = harness.play(frames, rate_hz, order=order)
    diag = harness.wait_idle(len(stamps))
    return stamps, harness.outputs(), diag


@pytest.mark.timeout(150)
@pytest.mark.parametrize("output_resolution", ["network", "camera"])
def test_depth_stream(output_resolution, start_node, make_harness, fast_params, textured_frames):
    """Images published *before* their poses still get depth, with the input header and the right K."""
    camera = output_resolution == "camera"
    node = start_node({**fast_params, "output_resolution": output_resolution, "publish_points": not camera}, DOMAIN)
    harness = make_harness(DOMAIN)
    stamps, outputs, diag = _play_and_collect(harness, node, textured_frames)
    by_stamp = {f.stamp_ns: f for f in textured_frames}

    assert len(outputs) >= 5, f"only {len(outputs)} depth maps; diagnostics {diag}"
    assert harness.frames_accounted(diag), diag
    assert int(diag["frames_in"]) == len(stamps)
    assert int(diag["dropped.no_pose"]) == 0, "images that precede their pose must wait for it"
    assert int(diag["bad_message.total"]) == 0

    h_in, w_in = textured_frames[0].image_hw3.shape[:2]
    want_hw = (h_in, w_in) if camera else (fast_params["network_height"], fast_params["network_width"])
    want_K = scale_intrinsics(textured_frames[0].K_33, (h_in, w_in), want_hw)
    l1_pred, l1_const = [], []
    for stamp, rec in sorted(outputs.items()):
        assert stamp in by_stamp
        header = (stamp, harness.frame_id)
        assert rec.depth_header == header and rec.confidence_header == header
        assert (rec.info.header.stamp.sec, rec.info.header.stamp.nanosec) == divmod(stamp, 10**9)
        assert rec.info.header.frame_id == harness.frame_id
        assert rec.depth_hw.shape == want_hw == rec.confidence_hw.shape
        assert (rec.info.height, rec.info.width) == want_hw
        np.testing.assert_allclose(np.asarray(rec.info.k).reshape(3, 3), want_K, atol=1e-9)
        np.testing.assert_allclose(np.asarray(rec.info.p).reshape(3, 4)[:, :3], want_K, atol=1e-9)
        assert np.all((rec.confidence_hw >= 0) & (rec.confidence_hw <= 1))
        gt = harness.gt_at(by_stamp[stamp].depth_hw, want_hw)
        pred = compute_metrics(rec.depth_hw, gt)
        const = compute_metrics(np.full(want_hw, np.nanmedian(gt), np.float32), gt)
        assert pred is not None and pred.coverage > 0.95
        l1_pred.append(pred.l1_rel)
        l1_const.append(const.l1_rel)
        if not camera:
            assert rec.points_header == header
            np.testing.assert_array_equal(rec.points_hw3[..., 2], rec.depth_hw)
    print(
        f"{output_resolution}: {len(outputs)} depth maps, L1-rel {np.mean(l1_pred):.3f} vs constant median "
        f"{np.mean(l1_const):.3f}; inference {diag['inference_latency_mean_ms']} ms"
    )
    assert np.mean(l1_pred) < 0.75 * np.mean(l1_const), (np.mean(l1_pred), np.mean(l1_const))
    assert node.stop() == 0 and "Traceback" not in node.stderr, node.stderr


@pytest.mark.timeout(90)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_exits_cleanly_while_streaming(sig, start_node, make_harness, fast_params, textured_frames):
    node = start_node(fast_params, DOMAIN)
    harness = make_harness(DOMAIN)
    harness.wait_for_node(node)
    harness.play(textured_frames[:15], 10.0)
    assert harness.wait_until(lambda: bool(harness.outputs()), 10.0), "no depth before the signal"
    harness.play(textured_frames[15:18], 10.0)  # the worker is busy when the signal comes
    rc = node.stop(sig)
    log = node.stderr
    assert rc == 0, log
    assert "Traceback" not in log and "Error" not in log, log
