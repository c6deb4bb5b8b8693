"""The live MaskMVS depth node: posed camera stream in, metric depth out (ROS 2).

Run it with ``maskmvs_node --ros-args --params-file config/maskmvs.yaml`` (or
``ros2 run maskmvs_ros maskmvs_node ...``). Every parameter is in
:data:`maskmvs_ros.stream.params.PARAMS`; the live ones (``min_confidence``, the
keyframe distances) can be changed with ``ros2 param set``.

Topics (relative names, remap as usual):

- in: ``image`` (sensor_msgs/Image) or, with ``image_transport: compressed``,
  ``image/compressed`` (sensor_msgs/CompressedImage, JPEG or PNG), ``camera_info``
  (sensor_msgs/CameraInfo), and the camera-to-world pose of the optical frame: ``pose``
  (PoseStamped, PoseWithCovarianceStamped or Odometry, by ``pose_type``; see
  ``camera_extrinsic``/``pose_is_body_frame``) or, with ``pose_source: tf``, ``/tf`` +
  ``/tf_static`` looked up from ``world_frame`` to the image's ``frame_id`` at its stamp.
- out (:class:`maskmvs_ros.msgs.ingest.Output`): ``depth/image_rect`` (32FC1 metres, NaN invalid or
  below ``min_confidence``) with ``depth/camera_info`` (K/P of the published size, no
  distortion), ``confidence/image_rect`` (32FC1, 0..1) with ``confidence/camera_info``,
  ``depth/points`` (PointCloud2 XYZ, optical frame, with ``publish_points``) and
  ``/diagnostics`` (diagnostic_msgs/DiagnosticArray). Every output carries the input image's
  header exactly, so depth_image_proc, nvblox and RTAB-Map pair them by exact time; the default
  size (``output_resolution: paired``) divides the colour image by an integer.

QoS (``input_qos`` / ``output_qos``: ``sensor_data | reliable | system_default``;
inputs keep the last 32 messages per topic, outputs the last 5): inputs default to
``reliable``. On Fast DDS's default transports a best-effort subscription loses a
large share of 640x480 and larger images (see the README's delivery table), a
reliable one loses none; a best-effort-only
publisher does not match it, which the node reports (incompatible QoS warning:
set ``input_qos:=sensor_data``). Outputs default to ``reliable``: a reliable
publisher feeds reliable subscribers (RTAB-Map's and nvblox's defaults) and
best-effort ones alike. ``config/fastdds_large_images.xml`` (a 32 MB
shared-memory segment, for every process) removes the losses and the late
small messages behind them.

Threads: callbacks run in a single-threaded executor and never wait for
inference; each input callback also handles the messages queued behind it on its
topic (up to 64), and while a topic comes faster than 250 Hz over the last 0.25 s (a flood) its callback
first waits up to 20 ms so that the burst is taken in one go
(:class:`maskmvs_ros.stream.worker.BatchPacer`): a flood of small messages costs an
executor wait cycle per batch, not per message, and leaves the CPU and the GIL to inference. They feed
:class:`maskmvs_ros.msgs.ingest.Ingest`, the rules replay runs
too: an image waits until its camera_info and a pose at or after its stamp
have arrived (so its pose is interpolated), for at most ``pose_wait_s`` of wall
time; stamps that go back are refused, a jump back by more than ``max_gap_s`` is a
clock reset. Ready frames are decoded, rectified and prepared
(:meth:`DepthPipeline.prepare`) and handed to one worker thread through a
:class:`maskmvs_ros.stream.worker.LatestSlot`. A newer frame replaces a waiting one,
which counts as dropped (busy), so the camera can outrun the model without a
backlog. Malformed messages are counted by kind, warned about (throttled) and
skipped. SIGINT and SIGTERM shut down cleanly (exit 0); a bad parameter or an
unusable device is one error line and exit code 2.
"""

from __future__ import annotations

import array
import contextlib
import enum
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.context import Context
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
    qos_profile_system_default,
)
from rclpy.subscription import Subscription
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2

from maskmvs_ros.errors import ConfigError, MaskMVSError
from maskmvs_ros.msgs import AdapterError, BadInputReason, FrameDecoder, Intrinsics, PoseType, rclpy_types
from maskmvs_ros.msgs.ingest import Ingest, Output, Released, Stream, output_messages
from maskmvs_ros.stream.diagnostics import HealthLevel, NodeStats
from maskmvs_ros.stream.params import (
    PARAMS,
    PARAMS_BY_NAME,
    RENAMED,
    NodeParams,
    ParamSpec,
    check_value,
    upgrade_names,
    validate_params,
)
from maskmvs_ros.stream.pipeline import DepthPipeline, DropReason, Job
from maskmvs_ros.stream.worker import BatchPacer, LatestSlot, trim_heap, tune_malloc

__all__ = [
    "NODE_NAME",
    "MaskMVSNode",
    "large_images_profile",
    "qos_from_param",
    "spin_until_shutdown",
    "tf_message_class",
    "main",
]

NODE_NAME = "maskmvs_node"
_RCLPY_PARAMS = ("use_sim_time", "start_type_description_service")  # declared by rclpy's Node itself
WARN_PERIOD_S = 5.0
INPUT_DEPTH = 32
"""Keep-last depth of the input subscriptions: a burst of up to this many messages per topic (a flood of bad
ones, an executor held up on a loaded machine) waits for the executor instead of pushing good ones out."""
_DRAIN_MAX = 64
"""Most messages of one input topic handled per executor callback (the first and those queued behind it)."""
_BATCH_PERIOD_S = 0.02
"""Longest wait of an input callback while its topic bursts, s (:class:`BatchPacer`)."""
_BURST_HZ = 250.0
"""Above this rate (messages/s) an input topic is taken in batches (no camera's images come as fast)."""
_INFO_OUTPUTS = (Output.DEPTH_INFO, Output.CONFIDENCE_INFO)
_LARGE_IMAGES_XML = "fastdds_large_images.xml"
MessageInfo = dict[str, Any]
"""rmw's message info as rclpy hands it to a two-argument callback (``source_timestamp``, ``received_timestamp``:
system clock, ns since the epoch; ``publication_sequence_number``)."""
_TF_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)  # tf2_ros' listener
_TF_STATIC_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

_POSE_MSGS = {
    PoseType.POSE_STAMPED: PoseStamped,
    PoseType.POSE_WITH_COVARIANCE: PoseWithCovarianceStamped,
    PoseType.ODOMETRY: Odometry,
}  # rclpy classes of maskmvs_ros.msgs.POSE_MSGTYPES
_LEVELS = {
    HealthLevel.OK: DiagnosticStatus.OK,
    HealthLevel.WARN: DiagnosticStatus.WARN,
    HealthLevel.ERROR: DiagnosticStatus.ERROR,
}


def large_images_profile() -> Path:
    """The shipped Fast DDS profile for large raw images (installed ``share/maskmvs_ros/config``, else the repo's)."""
    installed = Path(sys.prefix) / "share" / "maskmvs_ros" / "config" / _LARGE_IMAGES_XML
    return installed if installed.is_file() else Path(__file__).resolve().parents[1] / "config" / _LARGE_IMAGES_XML


def qos_from_param(name: str, depth: int = 5) -> QoSProfile:
    """The rclpy QoS of an ``input_qos`` / ``output_qos`` value (sensor_data and reliable keep the last ``depth``)."""
    if name == "sensor_data":
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=depth,
            reliability=qos_profile_sensor_data.reliability,
            durability=qos_profile_sensor_data.durability,
        )
    if name == "reliable":
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=depth,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
    if name == "system_default":
        return qos_profile_system_default
    raise ConfigError(f"qos: expected sensor_data, reliable or system_default, got {name!r}")


def tf_message_class() -> type:
    """``tf2_msgs.msg.TFMessage``; ConfigError when it is not installed (``make tf2-msgs`` builds it into .venv)."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError as err:
        raise ConfigError(
            "parameter pose_source: 'tf' needs the tf2_msgs Python package, which is not importable "
            f"({err}); a ROS install has it, in a pip install run `make tf2-msgs`"
        ) from err
    return TFMessage


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    d = spec.default
    kind = (
        ParameterType.PARAMETER_BOOL
        if isinstance(d, bool)
        else ParameterType.PARAMETER_INTEGER
        if isinstance(d, int)
        else ParameterType.PARAMETER_DOUBLE
        if isinstance(d, float)
        else ParameterType.PARAMETER_DOUBLE_ARRAY
        if isinstance(d, list)
        else ParameterType.PARAMETER_STRING
    )
    desc = ParameterDescriptor(name=spec.name, type=kind, description=spec.description, read_only=not spec.live)
    if spec.choices:
        desc.additional_constraints = f"one of: {', '.join(spec.choices)}"
    if spec.min is not None and spec.max is not None:
        if kind == ParameterType.PARAMETER_INTEGER:
            desc.integer_range = [IntegerRange(from_value=int(spec.min), to_value=int(spec.max), step=1)]
        elif kind == ParameterType.PARAMETER_DOUBLE:
            desc.floating_point_range = [FloatingPointRange(from_value=float(spec.min), to_value=float(spec.max))]
    return desc


def _plain(value: Any) -> Any:
    """A parameter value as plain Python (rclpy gives array.array for numeric arrays)."""
    return list(value) if isinstance(value, (array.array, np.ndarray)) else value


@dataclass(frozen=True)
class _Source:
    """What the worker needs of an input image: its header and when it arrived (monotonic s)."""

    header: Any
    received_s: float


class MaskMVSNode(Node):
    """Subscribes image + camera_info + pose, publishes depth, confidence, points, diagnostics."""

    def __init__(self, **node_kwargs: Any) -> None:
        # every override (params file, -p) arrives declared, as plain parameters: _declare_parameters checks them
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True, **node_kwargs)
        self._types = rclpy_types()
        self._params = self._declare_parameters()
        p = self._params
        try:  # the decoding path replay uses: camera_info, rectification, pose layout and extrinsic
            self._decoder = FrameDecoder.from_params(p)
        except AdapterError as err:  # pose_type is checked against its choices already
            raise ConfigError(f"parameter camera_extrinsic: {err}") from err
        self._pipeline = DepthPipeline(p)
        est = self._pipeline.estimator
        self.get_logger().info(
            f"{est.describe()} output_resolution={p.output_resolution} input_qos={p.input_qos} "
            f"output_qos={p.output_qos} image_transport={p.image_transport} pose_source={p.pose_source} "
            f"pose_wait_s={p.pose_wait_s} publish_points={p.publish_points} fusion_frames={p.fusion_frames} "
            f"fusion_tolerance={p.fusion_tolerance}"
        )
        self._stats = NodeStats(DropReason, BadInputReason, rate_window_s=5.0)
        tf_world = p.world_frame if p.pose_source == "tf" else None
        self._ingest = Ingest(p, self._pipeline, self._decoder, self, tf_world=tf_world)
        self._warned_s: dict[object, float] = {}
        self._closing = False

        qin, qout = qos_from_param(p.input_qos, INPUT_DEPTH), qos_from_param(p.output_qos)
        events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_qos)
        self._pubs: dict[Output, Any] = {
            o: self.create_publisher(CameraInfo if o in _INFO_OUTPUTS else Image, o.value, qout)
            for o in Output
            if o is not Output.POINTS
        }
        if p.publish_points:
            self._pubs[Output.POINTS] = self.create_publisher(PointCloud2, Output.POINTS.value, qout)
        self._pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # poses and camera_info first: when messages of all three are ready, the executor serves them in this order
        if tf_world is None:
            self._sub_pose = self._draining_subscription(
                _POSE_MSGS[self._decoder.pose_type], "pose", self._on_pose, qin, events
            )
            self._pose_topics = self._sub_pose.topic_name
        else:
            tf_msg = tf_message_class()
            self._sub_tf = self.create_subscription(tf_msg, "/tf", lambda m: self._on_tf(m, False), _TF_QOS)
            self._sub_tf_static = self.create_subscription(
                tf_msg, "/tf_static", lambda m: self._on_tf(m, True), _TF_STATIC_QOS
            )
            self._pose_topics = f"/tf ({p.world_frame} -> image frame_id)"
        self._sub_info = self._draining_subscription(CameraInfo, "camera_info", self._on_camera_info, qin, events)
        compressed = p.image_transport == "compressed"
        self._sub_image = self._draining_subscription(
            CompressedImage if compressed else Image,
            "image/compressed" if compressed else "image",
            self._on_image,
            qin,
            events,
        )
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.create_timer(p.diagnostics_period_s, self._on_diagnostics_timer)
        self.create_timer(p.diagnostics_period_s, self._on_heap_trim_timer)
        self.create_timer(max(p.pose_wait_s / 4, 0.005), lambda: self._prepare(self._ingest.poll(time.monotonic_ns())))
        self._slot = LatestSlot()
        self._worker = threading.Thread(target=self._work, name="maskmvs_inference", daemon=True)
        self._worker.start()

    def _draining_subscription(
        self, msg_type: type, topic: str, callback: Any, qos: QoSProfile, events: SubscriptionEventCallbacks
    ) -> Subscription:
        """A subscription whose callback, after ``callback(msg, info)``, takes and handles the messages behind it.

        ``info`` is rmw's message info of each message (``source_timestamp`` / ``received_timestamp``: system
        clock, ns since the epoch; 0 where the middleware gives none).

        rclpy's executor takes one message per subscription per wait cycle, and a cycle (rebuilding the wait
        set in Python) costs about 0.25 ms here, against ~0.03 ms to take and refuse a tiny message: a 1 kHz
        flood on one topic would fill its keep-last queue, and DDS would drop good messages with the bad. Up to
        ``_DRAIN_MAX`` more are taken per callback, so timers and the other topics still get their turn, and
        during a burst the callback first waits as :class:`BatchPacer` says (the executor sleeps, inference runs).
        """
        made: list[Subscription] = []
        pacer = BatchPacer(_BATCH_PERIOD_S, INPUT_DEPTH, _BURST_HZ)

        def drain(msg: Any, info: MessageInfo) -> None:
            wait_s = pacer.wait_s(time.monotonic())
            if wait_s > 0:  # a burst: let it queue (the CPU and the GIL go to inference meanwhile)
                time.sleep(wait_s)
            callback(msg, info)
            sub, count = made[0], 1
            for _ in range(_DRAIN_MAX):
                with sub.handle:  # as rclpy's executor takes a message (raises InvalidHandle once destroyed)
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                callback(taken[0], taken[1])
                count += 1
            pacer.done(time.monotonic(), count)

        # rclpy passes the message info to a two-argument callback; its type hint names only the one-argument form
        made.append(self.create_subscription(msg_type, topic, cast(Any, drain), qos, event_callbacks=events))
        return made[0]

    # -- parameters -----------------------------------------------------------------------------
    def _declare_parameters(self) -> NodeParams:
        """Declare PARAMS with descriptors; refuse unknown or bad overrides with a ConfigError.

        The overrides were declared as plain parameters (``automatically_declare_parameters_from_overrides``).
        Each is undeclared and read: an old name of RENAMED stands for its new one (with a warning), one of
        ours is coerced (e.g. 0 -> 0.0) and range-checked with our own message, anything else is refused.
        Then every parameter of PARAMS is declared with its descriptor and value.
        """
        given = {}
        for name in self.list_parameters([], 0).names:
            if name in _RCLPY_PARAMS or name.startswith("qos_overrides."):
                continue  # rclpy's own
            given[name] = _plain(self.get_parameter(name).value)
            self.undeclare_parameter(name)
        unknown = sorted(n for n in given if n not in PARAMS_BY_NAME and n not in RENAMED)
        if unknown:
            raise ConfigError(
                f"parameter {unknown[0]}: unknown parameter of {NODE_NAME} "
                f"(value {given[unknown[0]]!r}; the known ones are in config/maskmvs.yaml)"
            )
        given, notices = upgrade_names(given)
        for notice in notices:
            self.get_logger().warn(notice)
        values = {}
        for spec in PARAMS:
            value = check_value(spec, given[spec.name]) if spec.name in given else spec.default
            try:
                param = self.declare_parameter(spec.name, value, _descriptor(spec), ignore_override=True)
            except Exception as err:  # rclpy's ParameterException family
                raise ConfigError(f"parameter {spec.name}: {err}") from err
            values[spec.name] = _plain(param.value)
        return validate_params(values)

    def _live_changes(self, params: list[Parameter]) -> dict[str, Any]:
        """Our parameters among ``params`` as {name: value}; ConfigError for a non-live one."""
        changes = {}
        for param in params:
            spec = PARAMS_BY_NAME.get(param.name)
            if spec is None:
                continue  # rclpy's own (use_sim_time)
            if not spec.live:
                raise ConfigError(f"parameter {param.name}: not live; restart the node to change it")
            changes[param.name] = _plain(param.value)
        return changes

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate live changes (``ros2 param set``): non-live and bad values are refused with a reason."""
        try:
            self._params.replace(**self._live_changes(params))
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        """Apply accepted live changes to the pipeline (thresholds are read per frame)."""
        changes = self._live_changes(params)
        if changes:
            self._params = self._params.replace(**changes)
            self._pipeline.update_params(self._params)
            self.get_logger().info(f"parameters changed: {changes}")

    # -- input callbacks ------------------------------------------------------------------------
    def _warn(self, key: object, text: str) -> None:
        """Warn at most once per WARN_PERIOD_S per ``key`` (bad-message kinds get their own)."""
        now = time.monotonic()
        if now - self._warned_s.get(key, -WARN_PERIOD_S) >= WARN_PERIOD_S:
            self._warned_s[key] = now
            self.get_logger().warn(text)

    def bad(self, stream: Stream, reason: BadInputReason, text: str) -> None:
        """IngestListener: a refused message, counted and warned about (throttled per kind)."""
        topic = stream.value
        self._stats.record_bad(reason, topic)
        self._warn(reason, f"bad {topic} message ({reason.value}), skipped: {text}")

    def clock_reset(self, stream: Stream, back_s: float) -> None:
        """IngestListener: stamps jumped back (bag loop or restart)."""
        self.get_logger().warn(
            f"{stream.value} stamp jumped back {back_s:.3f} s: clock reset "
            "(bag loop or restart); pose and keyframe buffers cleared"
        )

    def _on_incompatible_qos(self, info: QoSRequestedIncompatibleQoSInfo) -> None:
        self._warn(
            "incompatible_qos",
            f"a publisher's QoS does not match input_qos={self._params.input_qos} "
            f"(policy id {info.last_policy_kind}); it is not received. A best-effort "
            "publisher needs input_qos:=sensor_data",
        )

    def _on_camera_info(self, msg: CameraInfo, info: MessageInfo) -> None:
        if self._ingest.on_camera_info(msg):
            raw, K = cast(Intrinsics, self._decoder.raw_intrinsics), cast(Intrinsics, self._decoder.intrinsics).K_33
            self.get_logger().info(
                f"camera_info: {raw.width}x{raw.height} px fx={K[0, 0]:.1f} fy={K[1, 1]:.1f} "
                f"cx={K[0, 2]:.1f} cy={K[1, 2]:.1f} distortion={raw.model.value or 'none'}"
            )
        self._prepare(self._ingest.poll(time.monotonic_ns()))

    def _on_pose(self, msg: Any, info: MessageInfo) -> None:
        self._prepare(self._ingest.on_pose(msg, time.monotonic_ns()))

    def _on_tf(self, msg: Any, static: bool) -> None:
        self._prepare(self._ingest.on_tf(msg, static, time.monotonic_ns()))

    def _on_image(self, msg: Image | CompressedImage, info: MessageInfo) -> None:
        now_ns, wall_ns = time.monotonic_ns(), time.time_ns()
        received_ns, written_ns = info.get("received_timestamp") or 0, info.get("source_timestamp") or 0
        queued_s = (wall_ns - received_ns) * 1e-9 if received_ns > 0 else None
        transport_s = (received_ns - written_ns) * 1e-9 if received_ns > 0 and written_ns > 0 else None
        self._stats.record_input(now_ns * 1e-9, queued_s, transport_s)
        self._prepare(self._ingest.on_image(msg, now_ns, token=_Source(msg.header, now_ns * 1e-9)))

    def _prepare(self, released: list[Released]) -> None:
        """Hand the jobs of released frames to the worker; count the drops."""
        for frame in released:
            out = frame.result
            if isinstance(out, Job):
                if self._slot.put(out) is not None:
                    self._stats.record_drop(DropReason.BUSY)
                continue
            self._stats.record_drop(out.reason, out.detail)
            if out.reason is DropReason.NO_POSE:
                self._warn(
                    out.detail,
                    f"no pose for image at {frame.stamp_ns} ns ({cast(enum.Enum, out.detail).value}) on "
                    f"{self._pose_topics} after waiting up to {self._params.pose_wait_s} s",
                )
            elif out.reason is DropReason.NO_CAMERA_INFO:
                self._warn("no_camera_info", f"no camera_info on {self._sub_info.topic_name} yet; dropping images")

    # -- inference worker -------------------------------------------------------------------------
    def _work(self) -> None:
        """Take the latest job, estimate depth, publish; never raises."""
        while (job := self._slot.take()) is not None:
            t0 = time.perf_counter()
            try:
                out = self._pipeline.run(job)
            except Exception as err:  # noqa: BLE001 - a bad frame must not kill the worker
                self._stats.record_error()
                self._warn("inference", f"inference failed ({type(err).__name__}): {err}")
                continue
            inference_s = time.perf_counter() - t0
            source: _Source = job.token
            try:
                self._publish(source.header, out)
            except Exception as err:  # noqa: BLE001
                if self._closing or not self.context.ok():  # shutting down (signal): nothing to report
                    return
                self._stats.record_error()
                self._warn("publish", f"publishing failed ({type(err).__name__}): {err}")
                continue
            now = time.monotonic()
            self._stats.record_output(now, inference_s, now - source.received_s)

    def _publish(self, header: Any, out: Any) -> None:
        for output, msg in output_messages(header, out, self._types, points=Output.POINTS in self._pubs):
            self._pubs[output].publish(msg)

    # -- diagnostics ------------------------------------------------------------------------------
    def _on_diagnostics_timer(self) -> None:
        waiting = [
            name
            for name, missing in (
                ("camera_info", not self._decoder.has_camera_info),
                ("pose", not self._ingest.has_pose),
            )
            if missing
        ]
        if waiting:
            self._warn(
                "waiting",
                f"waiting for {' and '.join(waiting)} (topics {self._sub_info.topic_name}, {self._pose_topics})",
            )
        est, kf = self._pipeline.estimator, self._pipeline.keyframes
        extra = [
            ("keyframes", len(kf)),
            ("keyframe_resets", kf.resets),
            ("tracking_losses", self._pipeline.poses.tracking_losses),
            ("clock_resets", self._ingest.clock_resets),
            ("waiting_for_pose", self._ingest.waiting),
            ("method", est.name),
            ("device", est.device),
            ("network_resolution", f"{est.width}x{est.height}"),
            ("output_resolution", self._params.output_resolution),
        ]
        snap = self._stats.snapshot(time.monotonic(), extra, " and ".join(waiting))
        if snap.transport_warning:  # also while the status reports something more urgent
            self._warn(
                "transport",
                f"{snap.transport_warning}: for raw images over 512 KB (640x480 rgb8 and up) Fast DDS's default "
                f"shared-memory segment is too small; export FASTRTPS_DEFAULT_PROFILES_FILE={large_images_profile()} "
                "in every process that sends or takes them (README: Large images over DDS)",
            )
        status = DiagnosticStatus(
            level=_LEVELS[snap.level],
            name=f"{self.get_name()}: depth",
            message=snap.message,
            hardware_id=str(est.device),
            values=[KeyValue(key=k, value=v) for k, v in snap.key_values()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub_diag.publish(msg)

    def _on_heap_trim_timer(self) -> None:
        """Give the freed heap back to the OS (glibc ``malloc_trim``): each frame frees megabytes of buffers."""
        trim_heap()

    def close(self) -> None:
        """Stop the worker (waits for the frame in flight)."""
        self._closing = True
        self._slot.close()
        self._worker.join(timeout=10.0)


@contextlib.contextmanager
def ros_session(args: list[str] | None) -> Iterator[None]:
    """``rclpy.init(args=args)`` ... ``rclpy.try_shutdown()``: the ``with rclpy.init(args=args):`` of later rclpy.

    rclpy 7.1 (Jazzy) installs its SIGINT and SIGTERM handlers in ``init`` but does not return a context
    manager yet. Bad ``--ros-args`` (or a params file rcl cannot parse) raise a ConfigError.
    """
    try:
        rclpy.init(args=args)
    except Exception as err:  # noqa: BLE001 - rclpy raises plain Exceptions for bad --ros-args or params
        raise ConfigError(f"ROS arguments: {err}".replace("\n", " ")) from err
    try:
        yield
    finally:
        rclpy.try_shutdown()


def spin_until_shutdown(executor: Executor, context: Context) -> None:
    """``executor.spin()`` until the context shuts down (Ctrl-C, SIGTERM: rclpy's signal handlers).

    A signal can shut the context down between the executor's check of it and its making the next wait
    set; rclpy 7.1 then raises ``RCLError`` ("the given context is not valid") instead of
    ``ExternalShutdownException``. Once the context is down that is a clean stop too; with the context up,
    an ``RCLError`` is a real error and propagates.
    """
    try:
        executor.spin()
    except _rclpy.RCLError:
        if context.ok():
            raise


def main(args: list[str] | None = None) -> int:
    """Console entry point ``maskmvs_node``: 0 on Ctrl-C / SIGTERM, 2 on a bad parameter or device."""
    tune_malloc()
    try:
        with ros_session(args):
            node = MaskMVSNode()
            try:
                executor = SingleThreadedExecutor()
                executor.add_node(node)
                spin_until_shutdown(executor, node.context)
            finally:
                node.close()
                node.destroy_node()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # Ctrl-C (KeyboardInterrupt) or SIGTERM (rclpy shuts the context down)
    except MaskMVSError as err:
        rclpy.logging.get_logger(NODE_NAME).error(str(err))
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
