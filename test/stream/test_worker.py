"""LatestSlot (the node's frame hand-over) and the malloc helpers, without ROS."""

from __future__ import annotations

import platform
import subprocess
import sys
import threading
import time

import pytest

from maskmvs_ros.stream.worker import BatchPacer, LatestSlot


def test_put_replaces_and_returns_the_waiting_item() -> None:
    slot = LatestSlot()
    assert slot.put("a") is None
    assert slot.put("b") == "a"
    assert slot.take() == "b"
    assert slot.put("c") is None  # taken: the slot was empty again
    assert slot.take(timeout_s=0.0) == "c"
    assert slot.take(timeout_s=0.01) is None  # empty: times out


def _blocked_consumer(slot: LatestSlot) -> tuple[threading.Thread, list[object]]:
    """A started thread blocked in ``slot.take()``, and the list its result lands in."""
    got: list[object] = []
    consumer = threading.Thread(target=lambda: got.append(slot.take()))
    consumer.start()
    time.sleep(0.05)
    assert consumer.is_alive() and not got, "take() returned before any put()"
    return consumer, got


def test_take_blocks_until_an_item_arrives() -> None:
    slot = LatestSlot()
    consumer, got = _blocked_consumer(slot)
    slot.put(42)
    consumer.join(timeout=5.0)
    assert got == [42]


def test_close_wakes_a_waiting_take_and_discards_the_item() -> None:
    slot = LatestSlot()
    consumer, got = _blocked_consumer(slot)
    slot.close()
    consumer.join(timeout=5.0)
    assert not consumer.is_alive() and got == [None]
    slot.put("late")
    assert slot.closed and slot.take() is None
    with pytest.raises(ValueError, match="None"):
        LatestSlot().put(None)


def test_fast_producer_slow_consumer_keeps_only_the_latest() -> None:
    """Every item is either taken or replaced (counted), taken items are in order, and the last one is taken."""
    slot, n = LatestSlot(), 2000
    taken: list[int] = []

    def consume() -> None:
        while (item := slot.take()) is not None:
            taken.append(item)
            if item == n - 1:
                return
            time.sleep(0.001)  # slower than the producer

    consumer = threading.Thread(target=consume)
    consumer.start()
    replaced = sum(slot.put(i) is not None for i in range(n))
    consumer.join(timeout=10.0)
    slot.close()
    assert not consumer.is_alive()
    assert taken[-1] == n - 1 and taken == sorted(set(taken))
    assert len(taken) + replaced == n
    assert replaced > 0, "the producer never outran the consumer"


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc mallopt / malloc_trim")
def test_malloc_helpers_apply_on_glibc_without_rclpy() -> None:
    code = (
        "import sys; from maskmvs_ros.stream.worker import tune_malloc, trim_heap; "
        "ok = tune_malloc() is True and isinstance(trim_heap(), bool); "
        "sys.exit(0 if ok and 'rclpy' not in sys.modules else 1)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


_FAULTS_PER_FRAME = """
import resource, sys
import numpy as np
from maskmvs_ros.core.estimator import DepthEstimator
from maskmvs_ros.core.estimator_config import EstimatorConfig
from maskmvs_ros.stream.worker import tune_malloc
from maskmvs_ros.types import PosedImage
if sys.argv[1] == "tuned":
    assert tune_malloc()
est = DepthEstimator.from_config(EstimatorConfig(height=240, width=320, precision="fp32"))
image = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
K = np.array([[520.0, 0.0, 320.0], [0.0, 520.0, 240.0], [0.0, 0.0, 1.0]])
poses = [np.eye(4) for _ in range(3)]
for i, T in enumerate(poses):
    T[0, 3] = 0.05 * i
ref, *nbrs = [est.prepare(PosedImage(np.roll(image, 3 * i, axis=1), K, T)) for i, T in enumerate(poses)]
for _ in range(5):
    est.estimate(ref, nbrs)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(6):
    est.estimate(ref, nbrs)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 6)
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc mallopt")
def test_tuned_malloc_keeps_a_frames_tensors_off_fresh_pages() -> None:
    """The estimator at 320x240 in fp32 (a neighbour's float32 warp is 19.7 MB): untuned, glibc maps its big
    tensors afresh and gives them back, so thousands of pages fault in on every frame (measured: 23000-28000);
    tuned, a few hundred at most. The bf16 default, whose uint8 warp allocates less, faulted 0-780 times per
    frame untuned, too few to show the difference.
    """

    def faults_per_frame(mode: str) -> float:
        run = subprocess.run([sys.executable, "-c", _FAULTS_PER_FRAME, mode], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        return float(run.stdout)

    untuned, tuned = faults_per_frame("default"), faults_per_frame("tuned")
    assert untuned > 2000, f"{untuned} page faults per frame untuned: the test no longer shows the cost"
    assert tuned < 0.1 * untuned, f"{tuned} page faults per frame with tune_malloc, {untuned} without"


def _pace(pacer: BatchPacer, arrivals_s: list[float], cost_s: float = 0.0) -> list[tuple[float, int]]:
    """Serve ``arrivals_s`` (sorted, s) as a draining callback would: (start time, messages taken) per callback."""
    now, i, calls = 0.0, 0, []
    while i < len(arrivals_s):
        now = max(now, arrivals_s[i])  # the executor wakes for the next message
        now += pacer.wait_s(now)
        taken = sum(1 for t in arrivals_s[i:] if t <= now)
        calls.append((now, taken))
        i += taken
        now += cost_s
        pacer.done(now, taken)
    return calls


def test_batch_pacer_leaves_a_camera_stream_alone() -> None:
    """30 and 90 Hz images, 200 Hz poses: one callback per message, none waits."""
    for rate_hz in (30.0, 90.0, 200.0):
        arrivals = [i / rate_hz for i in range(100)]
        calls = _pace(BatchPacer(0.02, 32, 250.0), arrivals, cost_s=0.001)
        assert [taken for _, taken in calls] == [1] * 100
        assert [start for start, _ in calls] == arrivals


def test_batch_pacer_leaves_a_camera_stream_handed_over_in_a_burst_alone() -> None:
    """A 30 Hz stream whose publisher stalled for 0.5 s and then sent the 15 frames it owed 1 ms apart, and one
    whose executor stalled (32 messages, a full queue, in one callback): nothing waits. Rated per callback
    (messages / time since the last one) the 1 ms steps read as 1 kHz and every frame after them waited.
    """
    arrivals = [i / 30 for i in range(30)] + [1.5 + i / 1000 for i in range(15)] + [1.6 + i / 30 for i in range(30)]
    calls = _pace(BatchPacer(0.02, 32, 250.0), arrivals, cost_s=0.0005)
    assert [start for start, _ in calls] == arrivals
    pacer = BatchPacer(0.02, 32, 250.0)
    pacer.done(1.0, 32)
    assert pacer.wait_s(1.01) == 0.0


def test_batch_pacer_takes_a_500hz_flood_in_batches_of_20ms() -> None:
    """Half of a 1 kHz flood on each of two topics."""
    arrivals = [i / 500 for i in range(1000)]
    calls = _pace(BatchPacer(0.02, 32, 250.0), arrivals, cost_s=0.0005)
    # Seen as a flood once 0.25 s hold more than 62 messages (0.13 s in), then ~10 messages a callback.
    flood = [c for c in calls if c[0] > 0.25]
    assert len(flood) < 750 / 8, len(flood)
    waits = [b[0] - a[0] for a, b in zip(flood, flood[1:])]
    assert all(0.0195 < w < 0.0215 for w in waits), waits
    assert max(taken for _, taken in calls) <= 11  # far from the keep-last depth of 32


def test_batch_pacer_waits_less_when_the_queue_would_fill() -> None:
    """A 5 kHz flood: 20 ms would queue 100 messages; it waits until about half the depth (16) have come."""
    arrivals = [i / 5000 for i in range(5000)]
    calls = _pace(BatchPacer(0.02, 32, 250.0), arrivals, cost_s=0.0005)
    assert max(taken for _, taken in calls) <= 24  # below the keep-last depth of 32: nothing lost
    assert len(calls) < 5000 / 8


def test_batch_pacer_stops_waiting_when_the_burst_ends() -> None:
    arrivals = [i / 1000 for i in range(200)] + [1.0 + i / 30 for i in range(10)]
    calls = _pace(BatchPacer(0.02, 32, 250.0), arrivals, cost_s=0.0005)
    tail = calls[-9:]
    assert [taken for _, taken in tail] == [1] * 9
    assert [start for start, _ in tail] == arrivals[-9:]
