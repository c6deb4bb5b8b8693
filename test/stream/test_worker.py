"""LatestSlot (the node's frame hand-over) and the malloc helpers, without ROS."""

from __future__ import annotations

import platform
import subprocess
import sys
import threading
import time

import pytest

from maskmvs_ros.stream.worker import LatestSlot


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
