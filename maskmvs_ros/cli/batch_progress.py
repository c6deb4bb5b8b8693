"""Frame progress of ``maskmvs batch`` workers, for the driver's frame bar (imports only ray).

Workers hand :class:`FrameProgress` to the replay harness as its progress
bar; it forwards the counts to one :class:`ProgressSink` actor, which the
driver polls. This module stays light: the sink's process imports it, and
nothing else of maskmvs_ros.
"""

from __future__ import annotations

from typing import Any

import ray

__all__ = ["ProgressSink", "FrameProgress"]


@ray.remote(num_cpus=0)
class ProgressSink:
    """Frames known and done per bag (the latest attempt of each)."""

    def __init__(self) -> None:
        self.totals: dict[str, int] = {}
        self.done: dict[str, int] = {}

    def start(self, name: str) -> None:
        """A bag started (its total is not known yet)."""
        self.totals[name], self.done[name] = 0, 0

    def set_total(self, name: str, frames: int) -> None:
        """The number of image frames of bag ``name``."""
        self.totals[name] = frames

    def add(self, name: str, frames: int) -> None:
        """``frames`` more frames of bag ``name`` are done."""
        self.done[name] = self.done.get(name, 0) + frames

    def snapshot(self) -> tuple[int, int]:
        """(images in the bags started so far, images done)."""
        return sum(self.totals.values()), sum(self.done.values())


class FrameProgress:
    """The interface ReplayHarness.run drives (``total = n``, ``refresh()``, ``update(n)``), sent to a sink."""

    def __init__(self, sink: Any, name: str) -> None:
        self._sink, self._name = sink, name
        sink.start.remote(name)

    @property
    def total(self) -> None:
        """Write-only: the bag's image count goes to the sink."""
        return None

    @total.setter
    def total(self, frames: int | None) -> None:
        self._sink.set_total.remote(self._name, int(frames or 0))

    def refresh(self) -> None:
        """Nothing to draw in a worker."""

    def update(self, frames: int = 1) -> None:
        """Report ``frames`` more frames done (a tqdm-like ``update``)."""
        self._sink.add.remote(self._name, frames)
