"""ROS-free helpers of the live node's inference worker (no rclpy import).

- :class:`LatestSlot`: the one-item mailbox between the executor thread,
  which prepares frames, and the single inference thread. A newer frame
  replaces a waiting one (latest-frame-only), so the camera can outrun the
  model without a backlog.
- :class:`BatchPacer`: how long an input callback waits so that a flood on
  its topic is taken in batches (one executor wait cycle per batch).
- :func:`tune_malloc` / :func:`trim_heap`: keep the resident memory of a
  long-running node flat under a stream of ~1 MB images, and a frame's
  multi-MB tensors on the heap instead of page-faulting fresh ``mmap`` pages
  on every frame (glibc only; no-ops elsewhere).

Example::

    slot = LatestSlot()
    assert slot.put("frame 1") is None
    assert slot.put("frame 2") == "frame 1"   # replaced: count it as dropped
    assert slot.take() == "frame 2"
    slot.close()                               # take() now returns None
"""

from __future__ import annotations

import collections
import ctypes
import ctypes.util
import math
import sys
import threading
from typing import Any

__all__ = ["LatestSlot", "BatchPacer", "tune_malloc", "trim_heap"]

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _M_ARENA_MAX = -1, -3, -8  # glibc mallopt parameters
_MMAP_THRESHOLD_BYTES = 256 << 20
"""Blocks below this come from the heap, not a fresh ``mmap`` (whose pages fault in again on every frame)."""
_TRIM_THRESHOLD_BYTES = 512 << 20
"""Free heap above this goes back to the OS at ``free``; below it, it waits for :func:`trim_heap`."""


class LatestSlot:
    """A one-item mailbox between threads: :meth:`put` replaces, :meth:`take` blocks.

    ``None`` is not a storable item: :meth:`take` returns None to say the slot
    was closed.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Any = None
        self._closed = False

    def put(self, item: Any) -> Any:
        """Store ``item``; return the item it replaced (None if the slot was empty)."""
        if item is None:
            raise ValueError("LatestSlot.put(item=None): None marks a closed slot")
        with self._cond:
            replaced, self._item = self._item, item
            self._cond.notify()
            return replaced

    def take(self, timeout_s: float | None = None) -> Any:
        """Wait for an item and remove it; None once closed (or after ``timeout_s`` seconds)."""
        with self._cond:
            self._cond.wait_for(lambda: self._item is not None or self._closed, timeout_s)
            item, self._item = self._item, None
            return None if self._closed else item

    def close(self) -> None:
        """Wake every :meth:`take`; they return None from now on (a waiting item is discarded)."""
        with self._cond:
            self._closed = True
            self._item = None
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called."""
        return self._closed


def _load_libc() -> Any:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    return libc if hasattr(libc, "malloc_trim") and hasattr(libc, "mallopt") else None


_LIBC = _load_libc()


class BatchPacer:
    """When one topic's callback should run: at once, or after a wait that lets a burst queue up.

    rclpy's executor pays a wait cycle (~0.25 ms of Python here) per wake-up, and a tiny message costs ~0.03 ms
    to take and refuse, so a flood is cheap only in batches. While a topic comes faster than ``burst_hz``
    (messages taken over the last ``window_s``), each callback waits until ``period_s`` after the previous one
    ended, or less where ``period_s`` would queue more than half of ``depth`` (the subscription's keep-last
    depth). A slower stream (a camera, its poses) never waits, also when a stalled executor or publisher hands
    it over in a burst: the window is long enough that a full queue (``depth`` messages) alone stays below
    ``burst_hz``.

    Args:
        period_s: longest wait from one callback's end to the next one's start, s.
        depth: the subscription's keep-last depth (messages).
        burst_hz: the rate above which a topic is taken in batches, messages/s.
        window_s: how far back the rate is counted, s (at least ``depth / burst_hz``).
    """

    def __init__(self, period_s: float, depth: int, burst_hz: float, window_s: float = 0.25) -> None:
        if not (period_s > 0 and burst_hz > 0) or depth < 2 or window_s < depth / burst_hz:
            raise ValueError(
                f"BatchPacer period_s={period_s} s, burst_hz={burst_hz} must be > 0, depth={depth} >= 2, "
                f"window_s={window_s} s >= depth / burst_hz"
            )
        self.period_s, self.half_depth, self.burst_hz = float(period_s), depth // 2, float(burst_hz)
        self.window_s = float(window_s)
        self._recent: collections.deque[tuple[float, int]] = collections.deque()
        self._count = 0  # messages taken by the callbacks in ``_recent``
        self._last_end_s: float | None = None
        self._wait_s = 0.0  # after the last callback's end

    def wait_s(self, now_s: float) -> float:
        """Seconds to wait at ``now_s`` (monotonic) before taking the topic's messages."""
        if self._last_end_s is None:
            return 0.0
        return max(0.0, self._last_end_s + self._wait_s - now_s)

    def done(self, now_s: float, taken: int) -> None:
        """A callback ended at ``now_s`` having taken ``taken`` messages (the first included)."""
        self._recent.append((now_s, taken))
        self._count += taken
        while self._recent[0][0] <= now_s - self.window_s:
            self._count -= self._recent.popleft()[1]
        rate_hz = self._count / self.window_s
        if rate_hz <= self.burst_hz:
            self._wait_s = 0.0
        else:  # a flood: wait at most until half the queue has come, at the latest rate if that is higher
            span_s = now_s - self._last_end_s if self._last_end_s is not None else math.inf
            latest_hz = taken / span_s if span_s > 0 else math.inf
            self._wait_s = min(self.period_s, self.half_depth / max(rate_hz, latest_hz))
        self._last_end_s = now_s


def tune_malloc() -> bool:
    """One malloc arena whose freed blocks are kept for the next frame (glibc ``mallopt``); True if applied.

    - ``M_ARENA_MAX`` 1: by default glibc gives each thread that contends for
      malloc its own arena; camera buffers (executor and DDS threads) and
      inference tensors (worker threads) then fragment several arenas, and
      resident memory creeps up by a few hundred MB before it levels off.
      One arena, trimmed once per diagnostics period (:func:`trim_heap`),
      keeps it within tens of MB.
    - ``M_MMAP_THRESHOLD`` 256 MB and ``M_TRIM_THRESHOLD`` 512 MB: a frame's
      multi-MB tensors (a neighbour's warp is 9.8 MB at 320x240) otherwise
      come from ``mmap`` and go back at ``free``, and their pages fault in
      again on every frame: 4600-12300 page faults per 320x240 frame, 8-21
      ms of system time. The heap keeps them until :func:`trim_heap`.

    Call it once, before the threads start.
    """
    if _LIBC is None:
        return False
    settings = (
        (_M_ARENA_MAX, 1),
        (_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES),
        (_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES),
    )
    return all([bool(_LIBC.mallopt(param, value)) for param, value in settings])


def trim_heap() -> bool:
    """Give free heap pages back to the OS (glibc ``malloc_trim(0)``); True if memory was released."""
    if _LIBC is None:
        return False
    return bool(_LIBC.malloc_trim(0))
