"""PoseWaitQueue and LatestSlot (the node's frame hand-over) and the malloc helpers, without ROS."""

from __future__ import annotations

import platform
import subprocess
import sys
import threading
import time

import pytest

from maskmvs_ros.worker import LatestSlot, PoseWaitQueue

MS = 1_000_000


def test_image_waits_for_a_pose_at_or_after_its_stamp() -> None:
    queue = PoseWaitQueue(max_wait_s=0.2, max_waiting=6)
    queue.note_pose(970 * MS)  # an older pose within max_pose_dt is not enough: wait to interpolate
    queue.push(1000 * MS, 10.0, "a")
    queue.push(1033 * MS, 10.03, "b")
    assert queue.pop_ready(10.05) == [] and len(queue) == 2
    queue.note_pose(1020 * MS)  # brackets a, not b
    assert queue.pop_ready(10.06) == ["a"]
    queue.note_pose(1000 * MS)  # an out-of-order pose does not move the newest stamp back
    assert queue.newest_pose_ns == 1020 * MS and queue.pop_ready(10.07) == []
    queue.note_pose(1033 * MS)  # exactly at b's stamp
    assert queue.pop_ready(10.08) == ["b"] and len(queue) == 0


def test_wait_ends_after_max_wait_or_with_too_many_waiting() -> None:
    queue = PoseWaitQueue(max_wait_s=0.2, max_waiting=3)
    queue.push(0, 5.0, "old")
    queue.push(40 * MS, 5.1, "young")
    assert queue.pop_ready(5.199) == []
    assert queue.pop_ready(5.2) == ["old"]  # waited out; the younger one still waits
    assert queue.pop_ready(5.25) == []
    for i in range(3):
        queue.push((80 + 40 * i) * MS, 5.26, i)
    assert queue.pop_ready(5.27) == ["young"]  # four waiting: the oldest goes at once
    assert queue.clear() == 3 and len(queue) == 0 and queue.newest_pose_ns is None
    with pytest.raises(ValueError, match="max_waiting=0"):
        PoseWaitQueue(max_wait_s=0.2, max_waiting=0)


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
    code = ("import sys; from maskmvs_ros.worker import tune_malloc, trim_heap; "
            "ok = tune_malloc() is True and isinstance(trim_heap(), bool); sys.exit(0 if ok and 'rclpy' not in sys.modules else 1)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
