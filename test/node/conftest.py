"""Helpers for the node tests over real DDS on localhost.

:class:`NodeProcess` runs ``maskmvs_node`` as a subprocess (its own PID, for
exit codes, stderr and resident memory); :class:`Harness` is a test-side rclpy
node in its own context and domain that publishes the node's inputs and
records its outputs. Each test module uses its own ``ROS_DOMAIN_ID``.
"""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.msgs import (
    camera_info_from_K,
    image_from_numpy,
    image_to_depth,
    make_header,
    pose_stamped_from_matrix,
    rclpy_types,
    stamp_ns,
)
from maskmvs_ros.msgs.pointcloud import pointcloud_to_xyz
from maskmvs_ros.types import SequenceFrame

REPO = Path(__file__).resolve().parents[2]
PARAMS_FILE = REPO / "config" / "maskmvs.yaml"
NODE_EXE = Path(sys.executable).parent / "maskmvs_node"
FRAME_ID = "camera_color_optical_frame"
# Short synthetic scans: keep the 5 cm baseline floor so the first frames get neighbours.
FAST = {
    "method": "planesweep",
    "device": "cpu",
    "threads": 1,
    "network_height": 120,
    "network_width": 160,
    "min_baseline_m": 0.05,
}
"""Small, CPU-friendly node settings shared by the tests."""
T = rclpy_types()


@functools.lru_cache(maxsize=4)
def textured_sequence(
    width: int = 320, height: int = 240, frames: int = 30, fps: float = 10.0
) -> tuple[SequenceFrame, ...]:
    """A textured synthetic sideways scan (seed 3; planesweep clearly beats a constant depth on it)."""
    cfg = SyntheticConfig(
        width=width, height=height, frames=frames, seed=3, trajectory="sideways", fps=fps, low_texture_fraction=0.0
    )
    return tuple(generate_sequence(cfg))


def _param_arg(name: str, value: Any) -> str:
    if isinstance(value, bool):
        value = "true" if value else "false"
    elif isinstance(value, (list, tuple)):
        value = "[" + ",".join(str(v) for v in value) + "]"
    return f"{name}:={value}"


def node_env(domain_id: int) -> dict[str, str]:
    """Environment of a node subprocess: localhost-only discovery in ``domain_id``."""
    env = dict(os.environ)
    env.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(domain_id),
        PYTHONUNBUFFERED="1",
        RCUTILS_COLORIZED_OUTPUT="0",
        PYTHONPATH=os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]),
    )
    return env


class NodeProcess:
    """``maskmvs_node --ros-args --params-file ... -p k:=v`` as a subprocess; stdout+stderr go to a log file."""

    def __init__(self, params: dict[str, Any], domain_id: int, log_dir: Path, params_file: Path | None = PARAMS_FILE):
        cmd = [str(NODE_EXE), "--ros-args"]
        if params_file is not None:
            cmd += ["--params-file", str(params_file)]
        for name, value in params.items():
            cmd += ["-p", _param_arg(name, value)]
        self.log_path = Path(log_dir) / f"maskmvs_node_{time.monotonic_ns()}.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            cmd, env=node_env(domain_id), stdout=subprocess.DEVNULL, stderr=self._log, cwd=REPO
        )
        self.pid = self.proc.pid

    @property
    def stderr(self) -> str:
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float = 60.0) -> int:
        """Wait for the process to exit by itself; its exit code."""
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            self._log.close()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        """Send ``sig`` and wait; kill after ``timeout`` (then the code is negative)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


@dataclass
class Received:
    """Outputs of the node for one stamp (arrays copied out of the messages)."""

    depth_hw: np.ndarray | None = None
    depth_header: tuple[int, str] | None = None
    depth_t_s: float | None = None  # the harness's depth callback (monotonic s)
    depth_dds_s: float | None = None  # the depth's receipt by this process's DDS reader (monotonic s)
    info: CameraInfo | None = None
    confidence_hw: np.ndarray | None = None
    confidence_header: tuple[int, str] | None = None
    confidence_info: CameraInfo | None = None
    points_hw3: np.ndarray | None = None
    points_header: tuple[int, str] | None = None


@dataclass
class Harness:
    """Test rclpy node: publishes image, camera_info, pose; records depth, infos, confidence, points, diagnostics."""

    domain_id: int
    frame_id: str = FRAME_ID
    keep_arrays: bool = True  # False: record headers and times only (long runs)
    reliable_qos: QoSProfile = field(
        default_factory=lambda: QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    )

    def __post_init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node("maskmvs_test_harness", context=self.context)
        q = self.reliable_qos
        self.pub_image = self.node.create_publisher(Image, "image", q)
        self.pub_info = self.node.create_publisher(CameraInfo, "camera_info", q)
        self.pub_pose = self.node.create_publisher(PoseStamped, "pose", q)
        self.lock = threading.Lock()
        self.received: dict[int, Received] = {}
        self.published_s: dict[int, float] = {}
        self.diagnostics: list[dict[str, str]] = []
        self.diagnostics_s: list[float] = []  # when each arrived (monotonic s)
        self.subs = [
            self.node.create_subscription(Image, "depth/image_rect", self._on_depth, q),
            self.node.create_subscription(CameraInfo, "depth/camera_info", self._on_info, q),
            self.node.create_subscription(Image, "confidence/image_rect", self._on_confidence, q),
            self.node.create_subscription(CameraInfo, "confidence/camera_info", self._on_confidence_info, q),
            self.node.create_subscription(PointCloud2, "depth/points", self._on_points, q),
            self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, q),
        ]
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._spin = threading.Thread(target=self._spin_loop, daemon=True)
        self._spin.start()

    def _spin_loop(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - context shut down under us
                return

    def _record(self, msg: Any) -> Received:
        return self.received.setdefault(stamp_ns(msg.header), Received())

    def _on_depth(self, msg: Image, info: dict[str, Any]) -> None:
        now_s, received_ns = time.monotonic(), info.get("received_timestamp") or 0
        with self.lock:
            rec = self._record(msg)
            depth_hw = image_to_depth(msg)
            rec.depth_hw = depth_hw.copy() if self.keep_arrays else np.empty((0, 0), np.float32)
            rec.depth_header = (stamp_ns(msg.header), msg.header.frame_id)
            rec.depth_t_s = now_s
            if received_ns > 0:  # the system clock's receipt on the monotonic clock
                rec.depth_dds_s = now_s - (time.time_ns() - received_ns) * 1e-9

    def _on_info(self, msg: CameraInfo) -> None:
        with self.lock:
            self._record(msg).info = msg

    def _on_confidence(self, msg: Image) -> None:
        with self.lock:
            rec = self._record(msg)
            conf_hw = image_to_depth(msg)
            rec.confidence_hw = conf_hw.copy() if self.keep_arrays else np.empty((0, 0), np.float32)
            rec.confidence_header = (stamp_ns(msg.header), msg.header.frame_id)

    def _on_confidence_info(self, msg: CameraInfo) -> None:
        with self.lock:
            self._record(msg).confidence_info = msg

    def _on_points(self, msg: PointCloud2) -> None:
        with self.lock:
            rec = self._record(msg)
            rec.points_hw3 = pointcloud_to_xyz(msg)
            rec.points_header = (stamp_ns(msg.header), msg.header.frame_id)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith("maskmvs_node"):
                with self.lock:
                    self.diagnostics.append({kv.key: kv.value for kv in status.values} | {"_message": status.message})
                    self.diagnostics_s.append(time.monotonic())

    # -- helpers ---------------------------------------------------------------------------------
    def wait_until(self, predicate: Callable[[], bool], timeout: float, period: float = 0.05) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(period)
        return predicate()

    def wait_for_node(
        self, node: NodeProcess | None = None, timeout: float = 60.0, inputs: Iterable[Any] | None = None
    ) -> None:
        """Block until the node's subscriptions (of ``inputs``, default image, camera_info and pose) and its
        depth publisher are matched (and it sent diagnostics).
        """
        inputs = list(inputs) if inputs is not None else [self.pub_image, self.pub_info, self.pub_pose]

        def ready() -> bool:
            if node is not None and not node.alive():
                raise AssertionError(f"maskmvs_node exited with {node.proc.returncode}:\n{node.stderr}")
            return (
                all(pub.get_subscription_count() > 0 for pub in inputs)
                and self.subs[0].get_publisher_count() > 0
                and bool(self.diagnostics)
            )

        assert self.wait_until(ready, timeout, 0.1), f"node not ready after {timeout} s:\n{node.stderr if node else ''}"
        time.sleep(0.5)  # let both ends of every match settle

    def publish_frame(
        self,
        frame: SequenceFrame,
        stamp: int | None = None,
        order: Iterable[str] = ("pose", "info", "image"),
        image_hw3: np.ndarray | None = None,
        K_33: np.ndarray | None = None,
    ) -> int:
        """Publish one posed frame (its own stamp unless ``stamp``); returns the stamp."""
        stamp = frame.stamp_ns if stamp is None else int(stamp)
        header = make_header(stamp, self.frame_id, T)
        image = frame.image_hw3 if image_hw3 is None else image_hw3
        K = frame.K_33 if K_33 is None else K_33
        for what in order:
            if what == "pose":
                self.pub_pose.publish(pose_stamped_from_matrix(frame.world_T_cam, make_header(stamp, "map", T), T))
            elif what == "info":
                self.pub_info.publish(camera_info_from_K(K, image.shape[1], image.shape[0], header, T))
            else:
                self.published_s[stamp] = time.monotonic()
                self.pub_image.publish(image_from_numpy(np.ascontiguousarray(image), "rgb8", header, T))
        return stamp

    def play(self, frames: Iterable[SequenceFrame], rate_hz: float, **kwargs: Any) -> list[int]:
        """Publish ``frames`` at ``rate_hz``; the stamps published."""
        stamps, t0 = [], time.monotonic()
        for i, frame in enumerate(frames):
            stamps.append(self.publish_frame(frame, **kwargs))
            time.sleep(max(0.0, t0 + (i + 1) / rate_hz - time.monotonic()))
        return stamps

    def latest_diagnostics(self) -> dict[str, str]:
        with self.lock:
            return dict(self.diagnostics[-1]) if self.diagnostics else {}

    def outputs(self) -> dict[int, Received]:
        """Stamps with a complete depth + camera_info + confidence triple."""
        with self.lock:
            return {
                s: r
                for s, r in self.received.items()
                if r.depth_hw is not None and r.info is not None and r.confidence_hw is not None
            }

    def wait_idle(self, node_frames_in: int, timeout: float = 20.0) -> dict[str, str]:
        """Wait until the diagnostics account for every frame (received = published + dropped); return them."""

        def settled() -> bool:
            d = self.latest_diagnostics()
            return bool(d) and int(d["frames_in"]) >= node_frames_in and self.frames_accounted(d)

        self.wait_until(settled, timeout, 0.2)
        return self.latest_diagnostics()

    @staticmethod
    def frames_accounted(diag: dict[str, str]) -> bool:
        """Every received image was published, dropped for one reason, or failed inference."""
        dropped = sum(int(v) for k, v in diag.items() if k.startswith("dropped.") and k.count(".") == 1)
        return int(diag["frames_in"]) == int(diag["frames_out"]) + dropped + int(diag["inference_errors"])

    @staticmethod
    def gt_at(depth_hw: np.ndarray, shape_hw: tuple[int, int]) -> np.ndarray:
        """Ground-truth depth reduced (or enlarged) to ``shape_hw`` by nearest neighbour."""
        return cv2.resize(depth_hw, (shape_hw[1], shape_hw[0]), interpolation=cv2.INTER_NEAREST)

    def close(self) -> None:
        self._stop.set()
        self._spin.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Soak tests run only when asked for (``make soak`` = ``pytest -m soak``), not in a plain ``pytest test/node``."""
    if "soak" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="soak test: run with `make soak` (pytest -m soak)")
    for item in items:
        if item.get_closest_marker("soak") is not None:
            item.add_marker(skip)


@pytest.fixture
def fast_params() -> dict[str, Any]:
    """Small, CPU-friendly node parameters (planesweep, 120x160 network, one torch thread)."""
    return dict(FAST)


@pytest.fixture(scope="session")
def textured_frames() -> tuple[SequenceFrame, ...]:
    """40 frames, 320x240 px, 10 Hz of the textured sideways scan."""
    return textured_sequence(frames=40)


@pytest.fixture
def start_node(tmp_path: Path):
    """``start_node(params, domain_id, params_file=PARAMS_FILE) -> NodeProcess``; stopped (SIGINT) after the test."""
    started: list[NodeProcess] = []

    def start(params: dict[str, Any], domain_id: int, params_file: Path | None = PARAMS_FILE) -> NodeProcess:
        node = NodeProcess(params, domain_id, tmp_path, params_file)
        started.append(node)
        return node

    yield start
    for node in started:
        node.stop()


@pytest.fixture
def make_harness():
    """``make_harness(domain_id, **harness_fields) -> Harness``; closed after the test."""
    made: list[Harness] = []

    def make(domain_id: int, **kwargs: Any) -> Harness:
        harness = Harness(domain_id, **kwargs)
        made.append(harness)
        return harness

    yield make
    for harness in made:
        harness.close()
