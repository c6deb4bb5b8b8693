"""Load: 640x480 at 30 Hz into a single-thread planesweep node. No backlog, drops counted, bounded memory.

The short version runs in CI; the 60 s version is ``make soak`` (``pytest -m soak``).

The node runs with best-effort inputs (``input_qos: sensor_data``), both
processes on the shipped Fast DDS profile (``config/fastdds_large_images.xml``, set in ``test/conftest.py``).
On the default 512 KB shared-memory segment Fast DDS loses a share of ~1 MB
best-effort images before they reach any subscriber (measured: 176-250 of 300
at 30 Hz into an idle rclpy subscriber, and 692 of 2250 in a ``make soak``
beside a training run): the node then got 9 Hz, which single-thread inference
nearly keeps up with, so the test's premise (30 Hz outruns the node) failed.
The counters must still account for every frame *received*, not published.
Resident memory is sampled at 6 Hz after warm-up (the first seconds: DDS
pools, torch start-up). The node trims the heap once a second, so RSS is a
sawtooth of about 60 MB; growth is measured on its per-second peaks, as the
median of the last quarter minus the median of the first quarter.
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np
import psutil
import pytest

from maskmvs_ros.core.geometry.poses import scale_intrinsics

DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own domain (the Makefile or the caller sets it)
RATE_HZ = 30.0
MAX_RSS_GROWTH_MB = 50.0


def _vga_frames(frames):
    """The textured scan upsampled to 640x480 (K scaled to match), played back and forth so the path is continuous."""
    h, w = frames[0].image_hw3.shape[:2]
    K = scale_intrinsics(frames[0].K_33, (h, w), (480, 640))
    images = [cv2.resize(f.image_hw3, (640, 480), interpolation=cv2.INTER_LINEAR) for f in frames]
    order = list(range(len(frames))) + list(range(len(frames) - 2, 0, -1))
    return [(images[i], frames[i]) for i in order], K


def _run_load(duration_s, warmup_s, input_qos, start_node, make_harness, fast_params, textured_frames):
    # the scan sweeps only ~13 cm: closer keyframes keep every frame supplied with neighbours
    keyframes = {"keyframe_min_distance": 0.03, "min_baseline_m": 0.02, "optimal_baseline_m": 0.06}
    node = start_node({**fast_params, **keyframes, "input_qos": input_qos}, DOMAIN)
    harness = make_harness(DOMAIN, keep_arrays=False)
    harness.wait_for_node(node)
    proc = psutil.Process(node.pid)
    loop, K = _vga_frames(textured_frames[:20])  # at 30 Hz: a 1.3 s sweep each way
    base_ns, period_ns = 100 * 10**9, int(1e9 / RATE_HZ)
    rss_mb, warm_rss_mb, warm_stamp = [], None, None
    t0 = time.monotonic()
    n = 0
    while (elapsed := time.monotonic() - t0) < duration_s:
        image, frame = loop[n % len(loop)]
        stamp = harness.publish_frame(frame, stamp=base_ns + n * period_ns, image_hw3=image, K_33=K)
        n += 1
        if warm_rss_mb is None and elapsed >= warmup_s:
            warm_rss_mb, warm_stamp = proc.memory_info().rss / 2**20, stamp
        elif warm_rss_mb is not None and n % 5 == 0:
            rss_mb.append(proc.memory_info().rss / 2**20)
        time.sleep(max(0.0, t0 + n / RATE_HZ - time.monotonic()))
    diag = harness.wait_idle(n, timeout=10.0)
    assert node.alive(), node.stderr

    outputs = harness.outputs()
    latencies_ms = np.array(
        [(r.depth_t_s - harness.published_s[s]) * 1e3 for s, r in outputs.items() if s >= warm_stamp]
    )
    inference_ms = float(diag["inference_latency_mean_ms"])
    p95_ms = float(np.percentile(latencies_ms, 95))
    per_s = int(RATE_HZ) // 5
    envelope_mb = [max(rss_mb[i : i + per_s]) for i in range(0, len(rss_mb) - per_s + 1, per_s)]  # per-second peaks
    quarter = max(1, len(envelope_mb) // 4)
    growth_mb = float(np.median(envelope_mb[-quarter:]) - np.median(envelope_mb[:quarter]))
    print(
        f"\nload {duration_s:.0f} s input_qos={input_qos}: published {n}, received {diag['frames_in']}, "
        f"depth {diag['frames_out']} "
        f"({diag['output_rate_hz']} Hz), dropped busy {diag['dropped.busy']}, "
        f"no_neighbours {diag['dropped.no_neighbours']}; inference mean {inference_ms:.1f} ms, "
        f"p95 {diag['inference_latency_p95_ms']} ms; end-to-end latency mean {latencies_ms.mean():.1f} ms "
        f"p95 {p95_ms:.1f} ms; RSS {warm_rss_mb:.1f} MB after warm-up, growth {growth_mb:+.1f} MB "
        f"(peak {max(rss_mb):.1f} MB)"
    )

    received = int(diag["frames_in"])
    assert received >= 0.25 * n, diag
    assert int(diag["dropped.busy"]) > 0.3 * received, f"30 Hz VGA must outrun single-thread inference: {diag}"
    assert harness.frames_accounted(diag), diag
    assert int(diag["dropped.no_neighbours"]) < 0.1 * received, diag
    assert len(latencies_ms) >= duration_s, f"only {len(latencies_ms)} depth maps after warm-up"
    assert p95_ms < 3.0 * inference_ms, f"backlog: p95 latency {p95_ms:.0f} ms vs inference {inference_ms:.0f} ms"
    assert growth_mb <= MAX_RSS_GROWTH_MB, f"RSS grew {growth_mb:.1f} MB after warm-up: {envelope_mb}"
    assert node.stop() == 0 and "Traceback" not in node.stderr


@pytest.mark.timeout(120)
def test_load_short(start_node, make_harness, fast_params, textured_frames):
    _run_load(22.0, 12.0, "sensor_data", start_node, make_harness, fast_params, textured_frames)


@pytest.mark.soak
@pytest.mark.timeout(300)
def test_load_soak(start_node, make_harness, fast_params, textured_frames):
    _run_load(75.0, 15.0, "sensor_data", start_node, make_harness, fast_params, textured_frames)
