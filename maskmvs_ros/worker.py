"""ROS-free helpers of the live node's inference worker (no rclpy import).

- :class:`PoseWaitQueue`: decoded images waiting for their pose. An image
  waits until a pose at or after its stamp has arrived (so its pose is
  interpolated, not the nearest older one), for at most ``max_wait_s`` of
  wall time; then it takes what the pose buffer gives. Replay applies the
  same rule in bag time.
- :class:`LatestSlot`: the one-item mailbox between the executor thread,
  which prepares frames, and the single inference thread. A newer frame
  replaces a waiting one (latest-frame-only), so the camera can outrun the
  model without a backlog.
- :func:`tune_malloc` / :func:`trim_heap`: keep the resident memory of a
  long-running node flat under a stream of ~1 MB images (glibc only; no-ops
  elsewhere).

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
import sys
import threading
from dataclasses import dataclass
from typing import Any

__all__ = ["PoseWaitQueue", "LatestSlot", "tune_malloc", "trim_heap"]

_M_ARENA_MAX = -8  # glibc mallopt parameter


@dataclass(frozen=True)
class _Entry:
    stamp_ns: int
    received_s: float
    item: Any


class PoseWaitQueue:
    """FIFO of images (any item) waiting for a pose at or after their stamp.

    Args:
        max_wait_s: longest wait of one image, s (the caller's monotonic clock).
        max_waiting: more images than this waiting releases the oldest at once.

    Stamps are int ns (header time), ``received_s`` / ``now_s`` monotonic
    seconds. The oldest image holds the younger ones, so they leave in order.
    """

    def __init__(self, max_wait_s: float, max_waiting: int) -> None:
        if not max_wait_s > 0 or int(max_waiting) < 1:
            raise ValueError(f"PoseWaitQueue max_wait_s={max_wait_s} must be > 0 s and max_waiting={max_waiting} >= 1")
        self.max_wait_s = float(max_wait_s)
        self.max_waiting = int(max_waiting)
        self._entries: collections.deque[_Entry] = collections.deque()
        self.newest_pose_ns: int | None = None
        """Newest stamp in the pose timeline (tracking losses included), ns."""

    def __len__(self) -> int:
        return len(self._entries)

    def push(self, stamp_ns: int, received_s: float, item: Any) -> None:
        """Queue ``item`` (an image stamped ``stamp_ns``, received at ``received_s``)."""
        self._entries.append(_Entry(int(stamp_ns), float(received_s), item))

    def note_pose(self, stamp_ns: int) -> None:
        """A pose (or a tracking loss) at ``stamp_ns`` entered the pose buffer."""
        stamp_ns = int(stamp_ns)
        self.newest_pose_ns = stamp_ns if self.newest_pose_ns is None else max(self.newest_pose_ns, stamp_ns)

    def pop_ready(self, now_s: float) -> list[Any]:
        """Remove and return, oldest first, the items whose pose has arrived or whose wait is over."""
        ready = []
        while self._entries:
            head = self._entries[0]
            pose_seen = self.newest_pose_ns is not None and self.newest_pose_ns >= head.stamp_ns
            if not pose_seen and now_s - head.received_s < self.max_wait_s and len(self._entries) <= self.max_waiting:
                break
            ready.append(self._entries.popleft().item)
        return ready

    def clear(self) -> int:
        """Forget the waiting items and the pose timeline (clock reset); the number of items discarded."""
        discarded = len(self._entries)
        self._entries.clear()
        self.newest_pose_ns = None
        return discarded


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


def tune_malloc() -> bool:
    """Use one malloc arena (glibc ``mallopt(M_ARENA_MAX, 1)``); True if applied.

    By default glibc gives each thread that contends for malloc its own
    arena; camera buffers (executor and DDS threads) and inference tensors
    (worker thread) then fragment several arenas, and resident memory creeps
    up by a few hundred MB before it levels off. One arena, trimmed once per
    diagnostics period (:func:`trim_heap`), keeps it within tens of MB.
    Call it once, before the threads start.
    """
    if _LIBC is None:
        return False
    return bool(_LIBC.mallopt(_M_ARENA_MAX, 1))


def trim_heap() -> bool:
    """Give free heap pages back to the OS (glibc ``malloc_trim(0)``); True if memory was released."""
    if _LIBC is None:
        return False
    return bool(_LIBC.malloc_trim(0))
