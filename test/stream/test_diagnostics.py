"""NodeStats and its parts: rates, latency windows, drop and bad-message counters, health level."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from maskmvs_ros.msgs.errors import BadInputReason
from maskmvs_ros.stream.diagnostics import HealthLevel, LatencyWindow, NodeStats, RateMeter
from maskmvs_ros.stream.pipeline import DropReason
from maskmvs_ros.stream.pose_buffer import PoseRefusal


class TestRateMeter:
    def test_steady_rate(self):
        meter = RateMeter(window_s=2.0)
        for i in range(100):  # 10 Hz for 10 s
            meter.tick(i * 0.1)
        assert meter.rate_hz(9.9) == pytest.approx(10.0, abs=0.5)
        assert meter.count == 100

    def test_start_up_uses_the_span_seen(self):
        meter = RateMeter(window_s=5.0)
        for i in range(4):  # 20 Hz, 0.15 s in
            meter.tick(i * 0.05)
        assert meter.rate_hz(0.15) == pytest.approx(20.0)

    def test_decays_to_zero_when_the_stream_stops(self):
        meter = RateMeter(window_s=1.0)
        for i in range(30):
            meter.tick(i / 30)
        assert meter.rate_hz(5.0) == 0.0
        assert meter.count == 30

    def test_empty_and_bad_window(self):
        assert RateMeter().rate_hz(3.0) == 0.0
        with pytest.raises(ValueError, match="window_s"):
            RateMeter(0.0)


class TestLatencyWindow:
    def test_mean_and_p95_in_ms(self):
        window = LatencyWindow(maxlen=1000)
        values_s = np.linspace(0.001, 0.1, 100)
        for v in values_s:
            window.add(v)
        assert window.mean_ms() == pytest.approx(values_s.mean() * 1e3)
        assert window.p95_ms() == pytest.approx(np.percentile(values_s, 95) * 1e3)

    def test_keeps_only_the_last(self):
        window = LatencyWindow(maxlen=3)
        for v in (10.0, 10.0, 0.1, 0.1, 0.1):
            window.add(v)
        assert len(window) == 3 and window.mean_ms() == pytest.approx(100.0)

    def test_empty_is_nan(self):
        assert np.isnan(LatencyWindow().mean_ms()) and np.isnan(LatencyWindow().p95_ms())


def _stats() -> NodeStats:
    return NodeStats(DropReason, BadInputReason, rate_window_s=1.0)


class TestNodeStats:
    def test_every_reason_and_kind_has_a_key(self):
        values = _stats().snapshot(0.0).as_dict()
        for reason in DropReason:
            assert values[f"dropped.{reason.value}"] == "0"
        for kind in BadInputReason:
            assert values[f"bad_message.{kind.value}"] == "0"
        for key in (
            "frames_in",
            "frames_out",
            "input_rate_hz",
            "output_rate_hz",
            "inference_latency_mean_ms",
            "inference_latency_p95_ms",
            "output_latency_mean_ms",
            "output_latency_p95_ms",
            "input_queue_latency_mean_ms",
            "input_queue_latency_p95_ms",
            "input_transport_latency_mean_ms",
            "input_transport_latency_p95_ms",
            "inference_errors",
        ):
            assert key in values

    def test_counts_drops_with_details_and_bad_messages_by_topic(self):
        stats = _stats()
        stats.record_drop(DropReason.BUSY)
        stats.record_drop(DropReason.NO_POSE, PoseRefusal.TOO_NEW)
        stats.record_drop(DropReason.NO_POSE, PoseRefusal.TOO_NEW)
        stats.record_drop(DropReason.NO_POSE, PoseRefusal.GAP)
        stats.record_bad(BadInputReason.TRUNCATED_DATA, "image")
        stats.record_bad(BadInputReason.BAD_QUATERNION, "pose")
        stats.record_bad(BadInputReason.BAD_QUATERNION, "pose")
        v = stats.snapshot(0.0, extra=[("keyframes", 7), ("device", "cpu")]).as_dict()
        assert v["dropped.busy"] == "1" and v["dropped.no_pose"] == "3"
        assert v["dropped.no_pose.too_new"] == "2" and v["dropped.no_pose.gap"] == "1"
        assert v["bad_message.truncated_data"] == "1" and v["bad_message.bad_quaternion"] == "2"
        assert v["bad_message.total"] == "3"
        assert v["bad_message.topic.image"] == "1" and v["bad_message.topic.pose"] == "2"
        assert v["keyframes"] == "7" and v["device"] == "cpu"
        assert stats.drops(DropReason.NO_POSE) == 3 and stats.bad(BadInputReason.BAD_QUATERNION) == 2

    def test_rates_and_latencies(self):
        stats = _stats()
        for i in range(20):
            t = i * 0.1
            stats.record_input(t)
            if i % 2 == 0:
                stats.record_output(t + 0.05, inference_s=0.04, latency_s=0.05)
        v = stats.snapshot(2.0).as_dict()
        assert float(v["input_rate_hz"]) == pytest.approx(10.0, abs=1.0)
        assert float(v["output_rate_hz"]) == pytest.approx(5.0, abs=1.0)
        assert float(v["inference_latency_mean_ms"]) == pytest.approx(40.0)
        assert float(v["output_latency_p95_ms"]) == pytest.approx(50.0)
        assert v["frames_in"] == "20" and v["frames_out"] == "10"

    def test_input_queue_and_transport_latencies_only_from_known_timestamps(self):
        stats = _stats()
        stats.record_input(0.0)  # no timestamps from the middleware
        v = stats.snapshot(0.5).as_dict()
        assert v["input_queue_latency_p95_ms"] == "nan" and v["input_transport_latency_mean_ms"] == "nan"
        for i in range(10):
            stats.record_input(0.1 * i, queued_s=0.001 * i, transport_s=0.002)
        stats.record_input(1.0, queued_s=1.0)  # a backlog of one second behind the callback
        v = stats.snapshot(1.0).as_dict()
        assert float(v["input_queue_latency_mean_ms"]) == pytest.approx((45.0 + 1000.0) / 11, rel=1e-6)
        assert float(v["input_queue_latency_p95_ms"]) > 9.0
        assert float(v["input_transport_latency_mean_ms"]) == pytest.approx(2.0)
        assert v["frames_in"] == "12"

    def test_slow_transport_warns(self):
        stats = _stats()
        for i in range(20):
            stats.record_input(0.05 * i, queued_s=0.001, transport_s=0.03)
        stats.record_output(1.0, 0.05, 0.1)
        ok = stats.snapshot(1.0)
        assert ok.level is HealthLevel.OK and not ok.transport_warning
        for i in range(20):  # DDS now hands every image over a second late
            stats.record_input(1.0 + 0.05 * i, queued_s=0.001, transport_s=1.0)
        stats.record_output(2.0, 0.05, 0.1)
        slow = stats.snapshot(2.0)
        assert slow.level is HealthLevel.WARN and slow.transport_warning == slow.message
        assert "1000 ms" in slow.message and "transport" in slow.message
        waiting = stats.snapshot(2.0, waiting_for="pose")  # a more urgent status keeps the transport's text apart
        assert waiting.message == "waiting for pose" and "1000 ms" in waiting.transport_warning

    def test_levels(self):
        stats = _stats()
        assert stats.snapshot(0.0, waiting_for="camera_info").level is HealthLevel.WARN
        stats.record_input(0.0)
        stats.record_output(0.1, 0.05, 0.1)
        healthy = stats.snapshot(0.2)
        assert healthy.level is HealthLevel.OK and "Hz" in healthy.message
        stats.record_input(5.0)
        assert stats.snapshot(5.0).level is HealthLevel.WARN  # images but no depth lately
        for _ in range(3):
            stats.record_error()
        assert stats.snapshot(5.0).level is HealthLevel.ERROR

    def test_thread_safe_counting(self):
        stats = _stats()

        def hammer():
            for _ in range(2000):
                stats.record_drop(DropReason.BUSY)
                stats.record_input(0.0)

        threads = [threading.Thread(target=hammer) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        v = stats.snapshot(0.0).as_dict()
        assert v["dropped.busy"] == "8000" and v["frames_in"] == "8000"
