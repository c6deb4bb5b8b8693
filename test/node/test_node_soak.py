"""Soak (``make soak``; excluded from ``make test``): the shipped profile for ``MASKMVS_SOAK_S`` seconds
(default 600) at 30 Hz on 640x480 images, each pose published one frame after its image.

It reports, and checks:

* resident memory growth after warm-up, on per-second peaks (the node trims its heap once a second):
  median of the last quarter minus median of the first quarter, <= 50 MB;
* end-to-end output latency (image published -> depth received) p50 / p95 per window of 60 s
  (a fifth of the run when that is shorter); the p95 must not drift upward: the last window's p95 is
  at most 1.5 x the first window's + 50 ms;
* ``frames_in = frames_out + drops (+ inference errors)`` at the end, from the node's diagnostics.
"""

from __future__ import annotations

import json
import os
import time

import cv2
import numpy as np
import psutil
import pytest

from maskmvs_ros.core.geometry.poses import scale_intrinsics
from maskmvs_ros.core.model import default_weights_path
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence

DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own domain (the Makefile or the caller sets it)
DURATION_S = float(os.environ.get("MASKMVS_SOAK_S", "600"))
RATE_HZ = 30.0
MAX_RSS_GROWTH_MB = 50.0


def _loop():
    """A 1.4 m sideways scan (90 frames, rendered at 320x240, shown at 640x480), back and forth."""
    cfg = SyntheticConfig(
        width=320, height=240, frames=90, seed=3, trajectory="sideways", fps=10.0, low_texture_fraction=0.0
    )
    frames = list(generate_sequence(cfg))
    K = scale_intrinsics(frames[0].K_33, (240, 320), (480, 640))
    images = [cv2.resize(f.image_hw3, (640, 480), interpolation=cv2.INTER_LINEAR) for f in frames]
    order = list(range(len(frames))) + list(range(len(frames) - 2, 0, -1))
    return [(images[i], frames[i]) for i in order], K


def _windows(samples: list[tuple[float, float]], t_start: float, t_end: float) -> list[tuple[float, int, float, float]]:
    """(window start s, count, p50 ms, p95 ms) of (time, latency ms) samples."""
    width = min(60.0, (t_end - t_start) / 5)
    out = []
    for k in range(int((t_end - t_start) // width)):
        lo = t_start + k * width
        got = [ms for t, ms in samples if lo <= t < lo + width]
        if got:
            out.append((lo - t_start, len(got), float(np.percentile(got, 50)), float(np.percentile(got, 95))))
    return out


@pytest.mark.soak
@pytest.mark.timeout(DURATION_S + 300)
def test_soak_default_profile(start_node, make_harness):
    if not default_weights_path().is_file():
        pytest.skip("no shipped weights in this install (the default profile is method: maskmvs)")
    # Both processes on the shipped Fast DDS profile (test/conftest.py), as the README says for 640x480 raw
    # images: on the default 512 KB shared-memory segment, a loaded machine made DDS deliver every image about
    # 1 s late for minutes (the node's input_transport_latency_p95_ms went from 27 to 1030 ms and stayed there).
    loop, K = _loop()
    node = start_node({}, DOMAIN)  # config/maskmvs.yaml as shipped
    harness = make_harness(DOMAIN, keep_arrays=False)
    harness.wait_for_node(node)
    proc = psutil.Process(node.pid)
    warmup_s = min(30.0, DURATION_S / 4)
    base_ns, period_ns = 100 * 10**9, int(1e9 / RATE_HZ)
    rss: list[tuple[float, float]] = []
    load: list[float] = []
    t0, n, pending = time.monotonic(), 0, None
    while (elapsed := time.monotonic() - t0) < DURATION_S:
        image, frame = loop[n % len(loop)]
        stamp = base_ns + n * period_ns
        harness.publish_frame(frame, stamp=stamp, order=("info", "image"), image_hw3=image, K_33=K)
        if pending is not None:  # the previous image's pose, one period late
            harness.publish_frame(pending[1], stamp=pending[0], order=("pose",))
        pending = (stamp, frame)
        n += 1
        if n % int(RATE_HZ / 5) == 0:
            rss.append((elapsed, proc.memory_info().rss / 2**20))
        if n % int(RATE_HZ * 10) == 0:
            load.append(os.getloadavg()[0])
        time.sleep(max(0.0, t0 + n / RATE_HZ - time.monotonic()))
    harness.publish_frame(pending[1], stamp=pending[0], order=("pose",))
    t_end = time.monotonic() - t0
    diag = harness.wait_idle(n, timeout=30.0)
    assert node.alive(), node.stderr

    outputs = harness.outputs()
    samples = sorted(
        (harness.published_s[s] - t0, (r.depth_t_s - harness.published_s[s]) * 1e3) for s, r in outputs.items()
    )
    windows = _windows([s for s in samples if s[0] >= warmup_s], warmup_s, t_end)
    # the same latency up to the depth's receipt by this process's DDS reader: without this process's own
    # executor backlog (it publishes 30 Hz of 640x480 images and takes in the depth and confidence)
    dds_samples = sorted(
        (harness.published_s[s] - t0, (r.depth_dds_s - harness.published_s[s]) * 1e3)
        for s, r in outputs.items()
        if r.depth_dds_s is not None
    )
    dds_windows = {w[0]: w for w in _windows([s for s in dds_samples if s[0] >= warmup_s], warmup_s, t_end)}
    warm = [mb for t, mb in rss if t >= warmup_s]
    per_s = 5
    peaks = [max(warm[i : i + per_s]) for i in range(0, len(warm) - per_s + 1, per_s)]
    quarter = max(1, len(peaks) // 4)
    growth_mb = float(np.median(peaks[-quarter:]) - np.median(peaks[:quarter]))
    dropped = {k: int(v) for k, v in diag.items() if k.startswith("dropped.") and k.count(".") == 1}
    print(
        f"\nsoak {DURATION_S:.0f} s at {RATE_HZ:.0f} Hz, 640x480, default profile, "
        f"loadavg (1 min) {min(load, default=0):.1f}-{max(load, default=0):.1f}: published {n}, "
        f"frames_in {diag['frames_in']}, frames_out {diag['frames_out']}, dropped {dropped}, "
        f"inference_errors {diag['inference_errors']}; inference mean {diag['inference_latency_mean_ms']} ms"
    )
    print(
        f"RSS after warm-up {peaks[0]:.0f} MB, end {peaks[-1]:.0f} MB, growth {growth_mb:+.1f} MB "
        f"(peak {max(warm):.0f} MB)"
    )
    with harness.lock:
        node_diag = list(zip(harness.diagnostics_s, harness.diagnostics))
    width_s = windows[1][0] - windows[0][0] if len(windows) > 1 else 60.0
    for start, count, p50, p95 in windows:
        # The node's own view during the window (the highest p95 of its last 300 frames it reported then):
        # input transport (its publisher's write -> DDS receipt), input queue (DDS receipt -> its image
        # callback) and output latency (its image callback -> depth published).
        lo, hi = t0 + warmup_s + start, t0 + warmup_s + start + width_s
        own = [d for t, d in node_diag if lo <= t < hi]

        def worst(key: str, own: list[dict[str, str]] = own) -> str:
            got = [float(d[key]) for d in own if key in d and d[key] != "nan"]
            return f"{max(got):.0f}" if got else "-"

        dds = dds_windows.get(start)
        dds_p95 = f"{dds[3]:6.0f}" if dds else "     -"
        print(
            f"latency window {start:5.0f} s: {count:4d} depth maps, p50 {p50:6.0f} ms, p95 {p95:6.0f} ms "
            f"(to this process's DDS reader: p95 {dds_p95} ms); the node's own p95 (most in the window): "
            f"transport {worst('input_transport_latency_p95_ms')}, input queue {worst('input_queue_latency_p95_ms')}"
            f", output {worst('output_latency_p95_ms')} ms"
        )

    if trace := os.environ.get("MASKMVS_SOAK_TRACE"):  # every sample and diagnostics message, for a closer look
        keys = ("input_transport_latency_p95_ms", "input_queue_latency_p95_ms", "output_latency_p95_ms", "frames_in")
        with open(trace, "w") as f:
            json.dump(
                {
                    "latency_ms": samples,
                    "dds_latency_ms": dds_samples,
                    "diagnostics": [(t - t0, {k: d.get(k) for k in keys}) for t, d in node_diag],
                    "loadavg": load,
                },
                f,
            )
        print(f"trace: {trace}")

    assert harness.frames_accounted(diag), diag
    assert int(diag["frames_in"]) >= 0.9 * n, f"published {n}, received {diag['frames_in']} (reliable QoS)"
    assert int(diag["frames_out"]) >= DURATION_S / 2, diag
    assert growth_mb <= MAX_RSS_GROWTH_MB, f"RSS grew {growth_mb:.1f} MB after warm-up: {peaks}"
    assert len(windows) >= 2
    assert windows[-1][3] <= 1.5 * windows[0][3] + 50.0, f"p95 latency drifted up: {windows}"
    assert node.stop() == 0 and "Traceback" not in node.stderr
