"""The replay loop: a bag through the live node's frame pipeline, into a bag (ROS-free).

:class:`ReplayHarness` reads the image, camera_info and pose (or ``/tf`` +
``/tf_static``) topics, plus optional ground-truth depth, in log-time order
and feeds them through the code the node runs: :class:`msg_adapters.frames.FrameDecoder`
and :class:`maskmvs_ros.pipeline.DepthPipeline` (pose association, keyframe
buffer, estimator). It writes ``depth`` (32FC1, m, NaN invalid),
``depth/camera_info`` and ``confidence`` (32FC1 in [0, 1]) under the output
namespace, each with the input image's header and log time.

Ordering, as in the node: an image waits in a FIFO until a pose at or after
its stamp has been seen (so a pose logged just after its image is used) and
a CameraInfo has arrived, or until ``max_wait_s`` of bag time has passed, or
the bag ends. An image is decoded with the newest CameraInfo when it leaves
the FIFO.

Deterministic mode (default) runs every frame that gets neighbours. With
``realtime`` a simulated single worker emulates the node's latest-frame-only
dropping at the bag's rate: each inference's wall time (``clock``) keeps the
worker busy for that long in bag time; a frame that becomes ready while it is
busy takes the one pending slot, and the frame it replaces is dropped as
``DropReason.BUSY``.

Per-frame results go, in image order, to observers (callables taking a
:class:`FrameOutcome`), once their ground truth (exact header stamp) is known:
the metrics and preview collectors of :mod:`maskmvs_ros.replay.report` and
:mod:`maskmvs_ros.replay.preview` are such observers.
"""

from __future__ import annotations

import collections
import enum
import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from maskmvs_ros.bag import BagQos, BagWriter, open_bag
from maskmvs_ros.bag.source import BadBagMessage, BagMessage, BagSource, ReadStopped
from maskmvs_ros.errors import BagError, ConfigError, MaskMVSError
from maskmvs_ros.params import NodeParams
from maskmvs_ros.pipeline import DepthOutput, DepthPipeline, Drop, DropReason, Job
from maskmvs_ros.replay.tf import TF_MSGTYPE, TfBuffer
from msg_adapters.camera_info import camera_info_from_K
from msg_adapters.errors import AdapterError, BadInputReason
from msg_adapters.flavours import rosbags_types, stamp_ns
from msg_adapters.frames import POSE_MSGTYPES, FrameDecoder, NoCameraInfoError
from msg_adapters.image import depth_to_image, image_from_numpy, image_to_depth
from msg_adapters.pose import PoseType

__all__ = ["ReplayOptions", "FrameOutcome", "ReplayResult", "ReplayHarness", "BadMessage", "output_topics"]

IMAGE_TYPE = "sensor_msgs/msg/Image"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
_GT_KEEP = 512  # ground-truth messages kept while waiting for their image
_OUTPUT_QOS = {"sensor_data": BagQos.SENSOR_DATA, "reliable": BagQos.RELIABLE, "system_default": BagQos.RELIABLE}


class BadMessage(enum.Enum):
    """Non-image messages refused while replaying (counted in ReplayResult.bad_messages)."""

    CAMERA_INFO = "camera_info"
    POSE = "pose"
    TF = "tf"
    GT_DEPTH = "gt_depth"
    UNDECODABLE = "undecodable"  # CDR that cannot be deserialised, or an unreadable chunk (any topic)


@dataclass(frozen=True)
class ReplayOptions:
    """What to read and write (topic names, modes); parameters come from NodeParams.

    Attributes:
        pose_from_tf: world frame id: take camera poses from ``/tf`` and
            ``/tf_static`` (chain to the image header's frame_id) instead of
            ``pose_topic``; the camera extrinsic and body flag are not applied.
        gt_depth_topic: ground-truth depth images (16UC1 mm or 32FC1 m),
            associated with images by exact header stamp.
        copy_inputs: also write every input topic read, unchanged.
        max_wait_s: longest (bag time) an image waits for a later pose, s.
    """

    image_topic: str = "/camera/image_raw"
    camera_info_topic: str = "/camera/camera_info"
    pose_topic: str = "/camera/pose"
    pose_from_tf: str | None = None
    gt_depth_topic: str | None = None
    output_namespace: str = "/camera"
    copy_inputs: bool = False
    realtime: bool = False
    overwrite: bool = False
    max_wait_s: float = 1.0
    tf_topic: str = "/tf"
    tf_static_topic: str = "/tf_static"


def output_topics(namespace: str) -> dict[str, str]:
    """``depth``, ``camera_info`` and ``confidence`` topic names under ``namespace``."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return {"depth": f"{ns}/depth", "camera_info": f"{ns}/depth/camera_info", "confidence": f"{ns}/confidence"}


@dataclass
class FrameOutcome:
    """What became of one input image (index = its position among the bag's images).

    ``output`` is set when depth was published, ``drop`` otherwise.
    ``image_hw3`` is the decoded (rectified) input, ``gt_depth_hw`` the ground
    truth (m, NaN invalid, input resolution) with the same stamp, if any.
    """

    index: int
    stamp_ns: int
    log_time_ns: int
    drop: Drop | None = None
    output: DepthOutput | None = None
    neighbour_stamps_ns: tuple[int, ...] = ()
    image_hw3: np.ndarray | None = None
    gt_depth_hw: np.ndarray | None = None
    inference_s: float | None = None
    _gt_done: bool = field(default=False, repr=False)

    @property
    def published(self) -> bool:
        """True when depth was published for this frame."""
        return self.output is not None


@dataclass
class ReplayResult:
    """Counts and settings of one replay run.

    ``undecodable`` lists the messages (and chunks) of the input that could
    not be decoded and were skipped; ``stopped`` says why and where reading
    ended early when the container could not be read any further (the
    output then holds every frame before that point).
    """

    input_path: Path
    output_path: Path
    frames_in: int = 0
    frames_out: int = 0
    drops: dict[DropReason, int] = field(default_factory=dict)
    drop_details: dict[str, int] = field(default_factory=dict)
    bad_messages: dict[BadMessage, int] = field(default_factory=dict)
    undecodable: list[BadBagMessage] = field(default_factory=list)
    stopped: str | None = None
    interrupted: bool = False
    method: str = ""
    weights: str | None = None
    planes_m: list[float] = field(default_factory=list)
    network_hw: tuple[int, int] = (0, 0)
    params: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    inference_s: list[float] = field(default_factory=list)
    wall_s: float = 0.0


@dataclass
class _Waiting:
    index: int
    stamp_ns: int
    log_time_ns: int
    msg: Any


class ReplayHarness:
    """Replays bags through one :class:`DepthPipeline` (see the module docstring).

    Args:
        params: node parameters (the same table as ``maskmvs_node``).
        options: topics and modes.
        pipeline: the pipeline to use (default: built from ``params``).
        clock: wall-clock seconds for timing inference (``time.perf_counter``).
    """

    def __init__(self, params: NodeParams, options: ReplayOptions | None = None,
                 pipeline: DepthPipeline | None = None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.params = params
        self.options = options or ReplayOptions()
        self._pipeline = pipeline
        self.clock = clock
        o = self.options
        topics = [o.image_topic, o.camera_info_topic, o.gt_depth_topic]
        topics += [o.tf_topic, o.tf_static_topic] if o.pose_from_tf else [o.pose_topic]
        named = [t for t in topics if t]
        if len(set(named)) != len(named):
            raise ConfigError(f"replay topics must differ, got {named}")
        if o.max_wait_s <= 0:
            raise ConfigError(f"max_wait_s: must be > 0 s, got {o.max_wait_s}")

    @property
    def pipeline(self) -> DepthPipeline:
        """The pipeline (estimator loaded on first use)."""
        if self._pipeline is None:
            self._pipeline = DepthPipeline(self.params)
        return self._pipeline

    # -- input checks -------------------------------------------------------------

    def check_inputs(self, bag: BagSource) -> list[str]:
        """Raise BagError unless the bag has the topics, types and messages needed; return the topics."""
        o = self.options
        counts = bag.message_counts()
        counts_known = any(counts.values())
        where = f"bag {str(bag.path)!r}"

        def need(topic: str, msgtype: str | set[str], what: str, hint: str = "") -> None:
            try:
                bag.require_topic(topic, msgtype)
            except BagError as err:
                raise BagError(f"{err}{hint}") from None
            if counts_known and counts.get(topic, 0) == 0:
                raise BagError(f"{where}: {what} topic {topic!r} has no messages{hint}")

        need(o.image_topic, IMAGE_TYPE, "image", " (--image-topic)")
        need(o.camera_info_topic, CAMERA_INFO_TYPE, "camera_info", " (--camera-info-topic): no camera_info")
        topics = [o.image_topic, o.camera_info_topic]
        if o.pose_from_tf:
            present = [t for t in (o.tf_topic, o.tf_static_topic) if t in bag.topics()]
            if not present:
                raise BagError(f"{where} has neither {o.tf_topic!r} nor {o.tf_static_topic!r} for "
                               f"--pose-from-tf; it has: {', '.join(sorted(bag.topics())) or 'no topics'}")
            for topic in present:
                bag.require_topic(topic, TF_MSGTYPE)
            if counts_known and not any(counts.get(t, 0) for t in present):
                raise BagError(f"{where}: no poses: {' and '.join(present)} have no messages")
            topics += present
        else:
            kind = PoseType(self.params.pose_type)
            hint = f" (--pose-type {kind.value}; other types: " + ", ".join(
                f"{k.value}={t}" for k, t in POSE_MSGTYPES.items() if k is not PoseType.TRANSFORM) + ")"
            need(o.pose_topic, POSE_MSGTYPES[kind], "pose", f": no poses{hint}")
            topics.append(o.pose_topic)
        if o.gt_depth_topic:
            need(o.gt_depth_topic, IMAGE_TYPE, "ground-truth depth", " (--gt-depth-topic)")
            topics.append(o.gt_depth_topic)
        return topics

    # -- the loop -----------------------------------------------------------------

    def run(self, input_path: str | Path, output_path: str | Path,
            observers: Iterable[Callable[[FrameOutcome], object]] = (),
            handle_sigint: bool = False, progress: Any = None) -> ReplayResult:
        """Replay ``input_path`` into a new bag at ``output_path``; see the module docstring.

        With ``handle_sigint`` a first Ctrl-C stops after the current frame
        and commits the output (marked interrupted, ``result.interrupted``);
        a second one interrupts at once (the bag is still committed).
        ``progress`` (e.g. a ``tqdm`` bar) gets ``total`` = the bag's image
        count and ``update(1)`` per finished frame.

        Raises:
            BagError: missing / corrupt input, missing topic, wrong type, no
                messages, output exists without ``overwrite``.
        """
        start = time.perf_counter()
        o = self.options
        result = ReplayResult(Path(input_path), Path(output_path))
        self._observers = list(observers)
        stop = threading.Event()
        previous = None
        if handle_sigint and threading.current_thread() is threading.main_thread():
            def on_sigint(signum: int, frame: Any) -> None:
                stop.set()
                signal.signal(signal.SIGINT, previous)

            previous = signal.signal(signal.SIGINT, on_sigint)
        try:
            with open_bag(input_path) as bag:
                topics = self.check_inputs(bag)
                self._progress = progress
                if progress is not None:
                    progress.total = bag.message_counts().get(o.image_topic) or None
                    progress.refresh()
                writer = BagWriter(output_path, overwrite=o.overwrite, keep_on_interrupt=True)
                pipeline = self.pipeline
                est = pipeline.estimator
                result.method, result.description = est.name, est.describe()
                result.weights = str(est.weights_path) if est.weights_path else None
                result.planes_m = [float(d) for d in est.planes_m]
                result.network_hw = (est.height, est.width)
                result.params = dict(self.params.values)
                with writer:
                    self._loop(bag, topics, writer, result, stop)
                    if stop.is_set():
                        result.interrupted = True
                        writer.close(interrupted=True)
        finally:
            if previous is not None and signal.getsignal(signal.SIGINT) is not previous:
                signal.signal(signal.SIGINT, previous)
            result.wall_s = time.perf_counter() - start
        return result

    def _loop(self, bag: BagSource, topics: list[str], writer: BagWriter, result: ReplayResult,
              stop: threading.Event) -> None:
        o, params = self.options, self.params
        self._result, self._writer = result, writer
        self._types = rosbags_types(writer.typestore)
        self._decoder = FrameDecoder.from_params(params)
        self._tf = TfBuffer(max_dt_s=params.max_pose_dt) if o.pose_from_tf else None
        self._out = output_topics(o.output_namespace)
        qos = _OUTPUT_QOS[params.output_qos]
        writer.add_topic(self._out["depth"], IMAGE_TYPE, qos)
        writer.add_topic(self._out["camera_info"], CAMERA_INFO_TYPE, qos)
        writer.add_topic(self._out["confidence"], IMAGE_TYPE, qos)
        if o.copy_inputs:
            types = bag.topics()
            for topic in topics:
                writer.add_topic(topic, types[topic], BagQos.LATCHED if topic == o.tf_static_topic else BagQos.RELIABLE)
        self._waiting: collections.deque[_Waiting] = collections.deque()
        self._outcomes: collections.deque[FrameOutcome] = collections.deque()
        self._gt: collections.OrderedDict[int, Any] = collections.OrderedDict()
        self._gt_newest: int | None = None
        self._newest_pose: int | None = None
        self._slot: Job | None = None
        self._busy_until = 0
        self._ended = False
        wait_ns = int(o.max_wait_s * 1e9)
        now = 0
        seen = dict.fromkeys(topics, 0)
        for m in self._readable(bag, topics):
            now = m.log_time_ns
            seen[m.topic] += 1
            if o.copy_inputs:
                writer.write(m.topic, now, m.msg)
            self._advance(now)
            while self._waiting and not stop.is_set() and now - self._waiting[0].log_time_ns > wait_ns:
                self._process(self._waiting.popleft(), now)  # waited long enough before this message came
            if m.topic == o.image_topic:
                self._waiting.append(_Waiting(result.frames_in, stamp_ns(m.msg.header), now, m.msg))
                result.frames_in += 1
            else:
                self._handle(m.topic, m.msg)
            while self._waiting and not stop.is_set() and (
                self._ready(self._waiting[0]) or now - self._waiting[0].log_time_ns > wait_ns
            ):
                self._process(self._waiting.popleft(), now)
            self._emit()
            if stop.is_set():
                break
        else:
            if result.stopped is None:
                self._check_seen(bag, seen)
            while self._waiting and not stop.is_set():
                self._process(self._waiting.popleft(), now)
            if not stop.is_set():
                self._advance(None)
        if self._slot is not None:  # interrupted with a frame queued: never inferred
            self._drop(self._slot.token[0], Drop(DropReason.BUSY))
            self._slot = None
        self._ended = True
        self._emit()

    def _readable(self, bag: BagSource, topics: list[str]) -> Iterable[BagMessage]:
        """The bag's messages up to where its container cannot be read (``result.stopped``)."""
        result = self._result
        messages = bag.messages(topics)
        try:
            yield from messages
        except ReadStopped as err:
            result.stopped = str(err)
        finally:
            result.undecodable = list(bag.bad_messages)
            if result.undecodable:
                result.bad_messages[BadMessage.UNDECODABLE] = len(result.undecodable)

    def _check_seen(self, bag: BagSource, seen: dict[str, int]) -> None:
        """Message counts of a bag whose index states none are only known at the end."""
        o = self.options
        empty = [t for t in (o.image_topic, o.camera_info_topic) if seen.get(t) == 0]
        pose_topics = [t for t in seen if t in (o.pose_topic, o.tf_topic, o.tf_static_topic)]
        if empty or not any(seen[t] for t in pose_topics):
            what = ", ".join(empty + ([] if any(seen[t] for t in pose_topics) else [f"poses ({', '.join(pose_topics)})"]))
            raise BagError(f"bag {str(bag.path)!r} has no messages for {what}")

    def _handle(self, topic: str, msg: Any) -> None:
        o, pipeline, bad = self.options, self.pipeline, self._result.bad_messages
        try:
            if topic == o.camera_info_topic:
                self._decoder.set_camera_info(msg)
            elif topic == o.gt_depth_topic:
                stamp = stamp_ns(msg.header)
                self._gt[stamp] = msg
                while len(self._gt) > _GT_KEEP:
                    self._gt.popitem(last=False)
                self._gt_newest = stamp if self._gt_newest is None else max(self._gt_newest, stamp)
            elif self._tf is not None:
                self._tf.add_message(msg, static=topic == o.tf_static_topic)
            else:
                stamp = stamp_ns(msg.header)
                pipeline.add_pose(stamp, self._decoder.decode_pose(msg))
                self._newest_pose = stamp if self._newest_pose is None else max(self._newest_pose, stamp)
        except AdapterError:
            kind = {o.camera_info_topic: BadMessage.CAMERA_INFO, o.gt_depth_topic: BadMessage.GT_DEPTH}.get(
                topic, BadMessage.POSE)
            bad[kind] = bad.get(kind, 0) + 1

    def _ready(self, waiting: _Waiting) -> bool:
        if not self._decoder.has_camera_info:
            return False  # its CameraInfo may be logged right after it
        if self._tf is not None:
            return self._tf.ready(self.options.pose_from_tf, waiting.msg.header.frame_id, waiting.stamp_ns)
        return self._newest_pose is not None and self._newest_pose >= waiting.stamp_ns

    def _drop(self, outcome: FrameOutcome, drop: Drop) -> None:
        outcome.drop = drop
        outcome._gt_done = True
        r = self._result
        r.drops[drop.reason] = r.drops.get(drop.reason, 0) + 1
        key = drop.reason.value + (f"/{drop.detail.value}" if drop.detail is not None else "")
        r.drop_details[key] = r.drop_details.get(key, 0) + 1

    def _process(self, waiting: _Waiting, now: int) -> None:
        """Decode, associate and prepare one image; run or queue its inference."""
        outcome = FrameOutcome(waiting.index, waiting.stamp_ns, waiting.log_time_ns)
        self._outcomes.append(outcome)
        msg, stamp = waiting.msg, waiting.stamp_ns
        try:
            rgb_hw3, K_33 = self._decoder.decode_image(msg)
        except NoCameraInfoError:
            return self._drop(outcome, Drop(DropReason.NO_CAMERA_INFO))
        except AdapterError as err:
            return self._drop(outcome, Drop(DropReason.BAD_MESSAGE, err.reason))
        outcome.image_hw3 = rgb_hw3
        if self._tf is not None:
            found = self._tf.lookup(self.options.pose_from_tf, msg.header.frame_id, stamp)
            if not found.ok:
                return self._drop(outcome, Drop(DropReason.NO_POSE, found.refusal))
            self.pipeline.add_pose(stamp, found.target_T_source)
        try:
            job = self.pipeline.prepare(stamp, rgb_hw3, K_33, token=(outcome, msg))
        except MaskMVSError:  # e.g. a K that does not fit the image (the node drops these alike)
            return self._drop(outcome, Drop(DropReason.BAD_MESSAGE, BadInputReason.BAD_INTRINSICS))
        if isinstance(job, Drop):
            return self._drop(outcome, job)
        outcome.neighbour_stamps_ns = tuple(int(n.stamp_ns) for n in job.neighbours)
        if not self.options.realtime:
            self._run(job)
            return None
        self._advance(now)
        if self._slot is None and self._busy_until <= now:
            self._busy_until = now + self._run(job)
        else:
            if self._slot is not None:
                self._drop(self._slot.token[0], Drop(DropReason.BUSY))
            self._slot = job
        return None

    def _advance(self, now: int | None) -> None:
        """Realtime: start the pending job whenever the simulated worker is free by ``now`` (None: the end)."""
        while self._slot is not None and (now is None or self._busy_until <= now):
            job, self._slot = self._slot, None
            self._busy_until += self._run(job)

    def _run(self, job: Job) -> int:
        """Infer, publish into the bag; returns the inference wall time in ns."""
        outcome, msg = job.token
        t0 = self.clock()
        out = self.pipeline.run(job)
        elapsed_s = self.clock() - t0
        outcome.output, outcome.inference_s = out, elapsed_s
        r, types, w = self._result, self._types, self._writer
        r.frames_out += 1
        r.inference_s.append(elapsed_s)
        header = msg.header
        h, wd = out.depth_hw.shape
        w.write(self._out["depth"], outcome.log_time_ns, depth_to_image(out.depth_hw, header, types))
        w.write(self._out["camera_info"], outcome.log_time_ns, camera_info_from_K(out.K_33, wd, h, header, types))
        w.write(self._out["confidence"], outcome.log_time_ns,
                image_from_numpy(np.ascontiguousarray(out.confidence_hw, dtype=np.float32), "32FC1", header, types))
        return int(round(elapsed_s * 1e9))

    def _resolve_gt(self, outcome: FrameOutcome) -> bool:
        if outcome._gt_done:
            return True
        if outcome.output is None:
            return False  # still waiting for inference (realtime slot)
        if not self.options.gt_depth_topic:
            outcome._gt_done = True
            return True
        msg = self._gt.pop(outcome.stamp_ns, None)
        if msg is not None:
            try:
                outcome.gt_depth_hw = image_to_depth(msg, max_pixels=self.params.max_image_pixels).copy()
            except AdapterError:
                bad = self._result.bad_messages
                bad[BadMessage.GT_DEPTH] = bad.get(BadMessage.GT_DEPTH, 0) + 1
            outcome._gt_done = True
        elif self._ended or (self._gt_newest is not None and self._gt_newest > outcome.stamp_ns):
            outcome._gt_done = True  # the GT stream has passed this stamp (or ended): none for it
        return outcome._gt_done

    def _emit(self) -> None:
        """Hand finished outcomes to the observers, in image order."""
        while self._outcomes and self._resolve_gt(self._outcomes[0]):
            outcome = self._outcomes.popleft()
            for observer in self._observers:
                observer(outcome)
            if self._progress is not None:
                self._progress.update(1)
