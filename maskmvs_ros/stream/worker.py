"""ROS-free helpers of the live node's inference worker (no rclpy import).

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

import ctypes
import ctypes.util
import sys
import threading
from typing import Any

__all__ = ["LatestSlot", "tune_malloc", "trim_heap"]

_M_ARENA_MAX = -8  # glibc mallopt parameter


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
