"""Run-time statistics of the depth node, ROS-free: rates, latencies, drop counters.

:class:`NodeStats` is fed by the node's callbacks and its inference worker
(from different threads; every method takes one lock) and summarised about
once a second by :meth:`NodeStats.snapshot` into a :class:`StatsSnapshot`,
whose :meth:`StatsSnapshot.key_values` the node publishes as
``diagnostic_msgs/KeyValue`` pairs on ``/diagnostics``.

Units: times are seconds on a monotonic clock (``time.monotonic()``) going in,
rates are Hz and latencies milliseconds coming out.

Counted things (keys of :meth:`StatsSnapshot.key_values`):

- ``frames_in`` / ``frames_out``: images received / depth maps published,
  ``input_rate_hz`` / ``output_rate_hz`` over the last ``rate_window_s``.
- ``inference_latency_{mean,p95}_ms``: estimator time per frame;
  ``output_latency_{mean,p95}_ms``: image received to depth published
  (includes waiting for the worker), over the last ``latency_window`` frames.
- ``input_queue_latency_{mean,p95}_ms``: image received by DDS to the node's
  image callback (the wait in the subscription's queue: an executor that falls
  behind shows here, not in ``output_latency``);
  ``input_transport_latency_{mean,p95}_ms``: image written by its publisher to
  received by DDS (system clock; across machines only as good as their clock
  sync). Both NaN when the middleware gives no timestamps.
- ``dropped.<reason>``: frames without depth, one key per drop reason
  (e.g. ``dropped.busy``), and ``dropped.<reason>.<detail>`` for the finer
  reason where one is known (e.g. ``dropped.no_pose.too_new``).
- ``bad_message.<kind>``: refused messages of any topic, one key per kind
  (e.g. ``bad_message.truncated_data``), ``bad_message.total``, and
  ``bad_message.topic.<topic>`` per topic.
- ``inference_errors``: estimator calls that raised.
"""

from __future__ import annotations

import collections
import enum
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RateMeter", "LatencyWindow", "NodeStats", "StatsSnapshot", "HealthLevel"]


class HealthLevel(enum.Enum):
    """Overall state, mapped by the node onto ``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = "ok"
    WARN = "warn"  # waiting for inputs, or no depth published lately
    ERROR = "error"  # inference keeps failing


class RateMeter:
    """Events per second over a sliding time window."""

    def __init__(self, window_s: float = 5.0) -> None:
        if not window_s > 0:
            raise ValueError(f"window_s={window_s} must be > 0")
        self.window_s = float(window_s)
        self._times_s: collections.deque[float] = collections.deque()
        self.count = 0
        self._first_s: float | None = None

    def tick(self, t_s: float) -> None:
        """Record one event at monotonic time ``t_s`` (s)."""
        self._times_s.append(float(t_s))
        self.count += 1
        if self._first_s is None:
            self._first_s = float(t_s)
        self._expire(t_s)

    def _expire(self, now_s: float) -> None:
        while self._times_s and self._times_s[0] < now_s - self.window_s:
            self._times_s.popleft()

    def rate_hz(self, now_s: float) -> float:
        """Events per second over the last ``window_s``, 0 when none.

        Until the first event is ``window_s`` old, the rate is taken over the
        span of the events seen so far.
        """
        self._expire(now_s)
        n = len(self._times_s)
        if self._first_s is not None and now_s - self._first_s >= self.window_s:
            return n / self.window_s
        if n < 2:
            return 0.0
        return (n - 1) / max(self._times_s[-1] - self._times_s[0], 1e-9)


class LatencyWindow:
    """Mean and 95th percentile of the last ``maxlen`` durations."""

    def __init__(self, maxlen: int = 300) -> None:
        self._values_s: collections.deque[float] = collections.deque(maxlen=int(maxlen))

    def add(self, duration_s: float) -> None:
        """Record one duration in seconds."""
        self._values_s.append(float(duration_s))

    def __len__(self) -> int:
        return len(self._values_s)

    def mean_ms(self) -> float:
        """Mean in ms (NaN when empty)."""
        return float(np.mean(self._values_s)) * 1e3 if self._values_s else float("nan")

    def p95_ms(self) -> float:
        """95th percentile in ms (NaN when empty)."""
        return float(np.percentile(self._values_s, 95)) * 1e3 if self._values_s else float("nan")


@dataclass(frozen=True)
class StatsSnapshot:
    """One summary of :class:`NodeStats` plus the node's own state.

    Attributes:
        values: ``(key, value)`` pairs in publishing order (see the module docstring).
        level: overall health.
        message: one-line summary for ``DiagnosticStatus.message``.
        transport_warning: what is slow where the images' DDS transport latency p95 is above
            ``NodeStats.transport_warn_s``, else empty (also when ``level`` reports something else).
    """

    values: list[tuple[str, str]]
    level: HealthLevel
    message: str
    transport_warning: str = ""

    def key_values(self) -> list[tuple[str, str]]:
        """The ``(key, value)`` pairs, values already formatted as strings."""
        return list(self.values)

    def as_dict(self) -> dict[str, str]:
        """The key/value pairs as a dict."""
        return dict(self.values)


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return "nan" if value != value else f"{value:.3f}"
    return str(value)


@dataclass
class NodeStats:
    """Thread-safe counters of the live node.

    Args:
        drop_reasons: the enum of frame-drop reasons (every member gets a key, zeros included).
        bad_kinds: the enum of bad-message kinds (likewise).
        rate_window_s: window of the input/output rates, s.
        latency_window: number of frames in the latency statistics.
        transport_warn_s: an input transport latency p95 above this (s) makes the level WARN.
    """

    drop_reasons: type[enum.Enum]
    bad_kinds: type[enum.Enum]
    rate_window_s: float = 5.0
    latency_window: int = 300
    transport_warn_s: float = 0.25
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    def __post_init__(self) -> None:
        self._inputs = RateMeter(self.rate_window_s)
        self._outputs = RateMeter(self.rate_window_s)
        self._inference = LatencyWindow(self.latency_window)
        self._latency = LatencyWindow(self.latency_window)
        self._queued = LatencyWindow(self.latency_window)
        self._transport = LatencyWindow(self.latency_window)
        self._drops: collections.Counter[enum.Enum] = collections.Counter()
        self._drop_details: collections.Counter[tuple[enum.Enum, enum.Enum]] = collections.Counter()
        self._bad: collections.Counter[enum.Enum] = collections.Counter()
        self._bad_topics: collections.Counter[str] = collections.Counter()
        self.inference_errors = 0
        self._last_output_s: float | None = None
        self._consecutive_errors = 0

    def record_input(self, t_s: float, queued_s: float | None = None, transport_s: float | None = None) -> None:
        """One image handed to the node's callback at monotonic ``t_s`` (s).

        Args:
            t_s: the callback's monotonic time, s.
            queued_s: how long it waited between its receipt by DDS and the callback, s (None: unknown).
            transport_s: its publisher's write to its receipt by DDS, s (None: unknown).
        """
        with self._lock:
            self._inputs.tick(t_s)
            if queued_s is not None:
                self._queued.add(queued_s)
            if transport_s is not None:
                self._transport.add(transport_s)

    def record_output(self, t_s: float, inference_s: float, latency_s: float) -> None:
        """One depth map published at ``t_s``: estimator time and receive-to-publish time, s."""
        with self._lock:
            self._outputs.tick(t_s)
            self._inference.add(inference_s)
            self._latency.add(latency_s)
            self._last_output_s = t_s
            self._consecutive_errors = 0

    def record_drop(self, reason: enum.Enum, detail: enum.Enum | None = None) -> None:
        """One frame that produced no depth, with the finer reason if known."""
        with self._lock:
            self._drops[reason] += 1
            if detail is not None:
                self._drop_details[(reason, detail)] += 1

    def record_bad(self, kind: enum.Enum, topic: str) -> None:
        """One refused message of ``topic`` (a frame drop is recorded separately)."""
        with self._lock:
            self._bad[kind] += 1
            self._bad_topics[topic] += 1

    def record_error(self) -> None:
        """One estimator call that raised."""
        with self._lock:
            self.inference_errors += 1
            self._consecutive_errors += 1

    def drops(self, reason: enum.Enum) -> int:
        """Frames dropped for ``reason`` so far."""
        with self._lock:
            return self._drops[reason]

    def bad(self, kind: enum.Enum) -> int:
        """Messages refused as ``kind`` so far."""
        with self._lock:
            return self._bad[kind]

    def snapshot(self, now_s: float, extra: Iterable[tuple[str, object]] = (), waiting_for: str = "") -> StatsSnapshot:
        """Summarise the counters at monotonic ``now_s``.

        Args:
            now_s: the monotonic clock now, s.
            extra: node state to append (keyframes, resets, device, ...), formatted with ``str``.
            waiting_for: non-empty while an input has never arrived (makes the level WARN).
        """
        with self._lock:
            transport_ms = self._transport.p95_ms()
            values: list[tuple[str, object]] = [
                ("frames_in", self._inputs.count),
                ("frames_out", self._outputs.count),
                ("input_rate_hz", self._inputs.rate_hz(now_s)),
                ("output_rate_hz", self._outputs.rate_hz(now_s)),
                ("inference_latency_mean_ms", self._inference.mean_ms()),
                ("inference_latency_p95_ms", self._inference.p95_ms()),
                ("output_latency_mean_ms", self._latency.mean_ms()),
                ("output_latency_p95_ms", self._latency.p95_ms()),
                ("input_queue_latency_mean_ms", self._queued.mean_ms()),
                ("input_queue_latency_p95_ms", self._queued.p95_ms()),
                ("input_transport_latency_mean_ms", self._transport.mean_ms()),
                ("input_transport_latency_p95_ms", transport_ms),
            ]
            values += [(f"dropped.{r.value}", self._drops[r]) for r in self.drop_reasons]
            values += [
                (f"dropped.{r.value}.{d.value}", n)
                for (r, d), n in sorted(
                    self._drop_details.items(), key=lambda item: (item[0][0].value, item[0][1].value)
                )
            ]
            values.append(("bad_message.total", sum(self._bad.values())))
            values += [(f"bad_message.{k.value}", self._bad[k]) for k in self.bad_kinds]
            values += [(f"bad_message.topic.{t}", n) for t, n in sorted(self._bad_topics.items())]
            values.append(("inference_errors", self.inference_errors))
            stale = self._last_output_s is None or now_s - self._last_output_s > 2 * self.rate_window_s
            erroring = self._consecutive_errors >= 3
            out_rate = self._outputs.rate_hz(now_s)
            in_rate = self._inputs.rate_hz(now_s)
        values += list(extra)
        transport_warning = (
            f"images reach the node {transport_ms:.0f} ms after they were published (DDS transport p95)"
            if transport_ms > 1e3 * self.transport_warn_s
            else ""
        )
        if erroring:
            level, message = HealthLevel.ERROR, f"inference failing ({self.inference_errors} errors)"
        elif waiting_for:
            level, message = HealthLevel.WARN, f"waiting for {waiting_for}"
        elif transport_warning:
            level, message = HealthLevel.WARN, transport_warning
        elif stale and in_rate > 0:
            level, message = HealthLevel.WARN, "images arrive but no depth was published lately (see dropped.*)"
        else:
            level, message = HealthLevel.OK, f"depth at {out_rate:.1f} Hz from {in_rate:.1f} Hz input"
        return StatsSnapshot([(k, _fmt(v)) for k, v in values], level, message, transport_warning)
