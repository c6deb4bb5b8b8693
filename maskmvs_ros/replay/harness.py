"""The replay loop: a bag through the live node's frame pipeline, into a bag (ROS-free).

:class:`ReplayHarness` reads the image, camera_info and pose (or ``/tf`` +
``/tf_static``) topics, plus optional ground-truth depth, in log-time order
and feeds them through the code the node runs: :class:`maskmvs_ros.msgs.ingest.Ingest`
(the wait rule, stamp order and clock resets, bad-input counting, decoding with
:class:`maskmvs_ros.msgs.frames.FrameDecoder`) and :class:`maskmvs_ros.stream.pipeline.DepthPipeline`
(pose association, keyframe buffer, estimator), on bag log time: an image waits
until its CameraInfo and a pose at or after its stamp have been logged, for at
most ``pose_wait_s`` s of bag time, or until the bag ends. It writes the node's
outputs (:class:`maskmvs_ros.msgs.ingest.Output`: ``depth/image_rect`` 32FC1 m, NaN
invalid, ``depth/camera_info``, ``confidence/image_rect`` in [0, 1],
``confidence/camera_info``) under the output namespace, each with the input
image's header and log time. Images may be ``sensor_msgs/Image`` or
``sensor_msgs/CompressedImage`` (by the topic's type), ground truth 16UC1 / 32FC1
or ``compressedDepth``.

Deterministic mode (default) runs every frame that gets neighbours. With
``realtime`` a simulated single worker emulates the node's latest-frame-only
dropping at the bag's rate: each inference's wall time (``clock``) keeps the
worker busy for that long in bag time; a frame that becomes ready while it is
busy takes the one pending slot, and the frame it replaces is dropped as
``DropReason.BUSY``.

The output is built in ``OUT.partial`` (:mod:`maskmvs_ros.replay.resume`):
each inferred frame's estimate is journaled there, so a killed replay can be
continued with ``resume`` (deterministic mode only) and ends with the same
bytes as an uninterrupted run.

Per-frame results go, in image order, to observers (callables taking a
:class:`FrameOutcome`), once their ground truth (exact header stamp) is known:
the metrics and preview collectors of :mod:`maskmvs_ros.replay.report` and
:mod:`maskmvs_ros.replay.preview` are such observers.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from maskmvs_ros.bag import BagQos, BagWriter, open_bag
from maskmvs_ros.bag.source import BadBagMessage, BagMessage, BagSource, ReadStopped
from maskmvs_ros.errors import BagError, ConfigError
from maskmvs_ros.msgs.compressed import compressed_depth_to_depth, is_compressed
from maskmvs_ros.msgs.errors import AdapterError, BadInputReason
from maskmvs_ros.msgs.flavours import rosbags_types, stamp_ns
from maskmvs_ros.msgs.frames import POSE_MSGTYPES, FrameDecoder
from maskmvs_ros.msgs.image import image_to_depth
from maskmvs_ros.msgs.ingest import Ingest, Output, Released, Stream, output_messages
from maskmvs_ros.msgs.pose import PoseType
from maskmvs_ros.msgs.tf_buffer import TF_MSGTYPE
from maskmvs_ros.replay.resume import PartialReplay, input_identity
from maskmvs_ros.stream.params import NodeParams
from maskmvs_ros.stream.pipeline import DepthOutput, DepthPipeline, Drop, DropReason, Job

__all__ = ["ReplayOptions", "FrameOutcome", "ReplayResult", "ReplayHarness", "BadMessage", "output_topics"]

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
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
        resume: continue the journal a killed run left in ``OUT.partial``.

    The wait for a later pose is the ``pose_wait_s`` parameter (bag time here).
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
    resume: bool = False
    tf_topic: str = "/tf"
    tf_static_topic: str = "/tf_static"


def output_topics(namespace: str) -> dict[Output, str]:
    """The node's output topic names under ``namespace`` (points excluded: replay writes none)."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return {o: f"{ns}/{o.value}" for o in Output if o is not Output.POINTS}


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
    output then holds every frame before that point). ``resumed`` counts the
    frames taken from a killed run's journal instead of inferred.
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
    resumed: int = 0


_BAD_STREAMS = {Stream.CAMERA_INFO: BadMessage.CAMERA_INFO, Stream.POSE: BadMessage.POSE, Stream.TF: BadMessage.TF}


@dataclass(frozen=True)
class _Token:
    """The replay's data of an image in the ingest: its index among the bag's images, log time, message."""

    index: int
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

    def __init__(
        self,
        params: NodeParams,
        options: ReplayOptions | None = None,
        pipeline: DepthPipeline | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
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
        if o.resume and o.realtime:
            raise ConfigError("--resume needs the deterministic mode; --realtime depends on wall-clock timing")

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

        need(o.image_topic, {IMAGE_TYPE, COMPRESSED_TYPE}, "image", " (--image-topic)")
        need(o.camera_info_topic, CAMERA_INFO_TYPE, "camera_info", " (--camera-info-topic): no camera_info")
        topics = [o.image_topic, o.camera_info_topic]
        if o.pose_from_tf:
            present = [t for t in (o.tf_topic, o.tf_static_topic) if t in bag.topics()]
            if not present:
                raise BagError(
                    f"{where} has neither {o.tf_topic!r} nor {o.tf_static_topic!r} for "
                    f"--pose-from-tf; it has: {', '.join(sorted(bag.topics())) or 'no topics'}"
                )
            for topic in present:
                bag.require_topic(topic, TF_MSGTYPE)
            if counts_known and not any(counts.get(t, 0) for t in present):
                raise BagError(f"{where}: no poses: {' and '.join(present)} have no messages")
            topics += present
        else:
            kind = PoseType(self.params.pose_type)
            hint = (
                f" (--pose-type {kind.value}; other types: "
                + ", ".join(f"{k.value}={t}" for k, t in POSE_MSGTYPES.items() if k is not PoseType.TRANSFORM)
                + ")"
            )
            need(o.pose_topic, POSE_MSGTYPES[kind], "pose", f": no poses{hint}")
            topics.append(o.pose_topic)
        if o.gt_depth_topic:
            need(o.gt_depth_topic, {IMAGE_TYPE, COMPRESSED_TYPE}, "ground-truth depth", " (--gt-depth-topic)")
            topics.append(o.gt_depth_topic)
        return topics

    # -- the loop -----------------------------------------------------------------

    def run(
        self,
        input_path: str | Path,
        output_path: str | Path,
        observers: Iterable[Callable[[FrameOutcome], object]] = (),
        handle_sigint: bool = False,
        progress: Any = None,
    ) -> ReplayResult:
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
        self._partial: PartialReplay | None = None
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
                pipeline = self.pipeline
                est = pipeline.estimator
                result.method, result.description = est.name, est.describe()
                result.weights = str(est.weights_path) if est.weights_path else None
                result.planes_m = [float(d) for d in est.planes_m]
                result.network_hw = (est.height, est.width)
                result.params = dict(self.params.values)
                self._partial = self._open_partial(Path(input_path), Path(output_path))
                writer = BagWriter(
                    output_path, overwrite=o.overwrite, keep_on_interrupt=True, partial_dir=self._partial.folder
                )
                with writer:
                    self._loop(bag, topics, writer, result, stop)
                    if stop.is_set():
                        result.interrupted = True
                        writer.close(interrupted=True)
        finally:
            if self._partial is not None:
                self._partial.close()
            if previous is not None and signal.getsignal(signal.SIGINT) is not previous:
                signal.signal(signal.SIGINT, previous)
            result.wall_s = time.perf_counter() - start
        return result

    def _open_partial(self, input_path: Path, output_path: Path) -> PartialReplay:
        """Lock ``OUT.partial`` (an existing output was refused before); a stale one per ``resume``/``overwrite``."""
        o, est = self.options, self.pipeline.estimator
        options = {k: v for k, v in dataclasses.asdict(o).items() if k not in ("overwrite", "resume")}
        weights = input_identity(est.weights_path) if est.weights_path else None
        header = {
            "input": input_identity(input_path),
            "weights": weights,
            "params": self.params.values,
            "options": options,
        }
        partial = PartialReplay(output_path, header, resume=o.resume, overwrite=o.overwrite)
        partial.open()
        return partial

    def _loop(
        self, bag: BagSource, topics: list[str], writer: BagWriter, result: ReplayResult, stop: threading.Event
    ) -> None:
        o, params = self.options, self.params
        self._result, self._writer = result, writer
        self._types = rosbags_types(writer.typestore)
        self._ingest = Ingest(params, self.pipeline, FrameDecoder.from_params(params), self, tf_world=o.pose_from_tf)
        self._out = output_topics(o.output_namespace)
        qos = _OUTPUT_QOS[params.output_qos]
        for output, topic in self._out.items():
            info = output in (Output.DEPTH_INFO, Output.CONFIDENCE_INFO)
            writer.add_topic(topic, CAMERA_INFO_TYPE if info else IMAGE_TYPE, qos)
        if o.copy_inputs:
            types = bag.topics()
            for topic in topics:
                writer.add_topic(topic, types[topic], BagQos.LATCHED if topic == o.tf_static_topic else BagQos.RELIABLE)
        self._outcomes: collections.deque[FrameOutcome] = collections.deque()
        self._gt: collections.OrderedDict[int, Any] = collections.OrderedDict()
        self._gt_newest: int | None = None
        self._slot: Job | None = None
        self._busy_until = 0
        self._ended = False
        self._stop = stop
        now = 0
        seen = dict.fromkeys(topics, 0)
        for m in self._readable(bag, topics):
            now = m.log_time_ns
            seen[m.topic] += 1
            if o.copy_inputs:
                writer.write(m.topic, now, m.msg)
            self._advance(now)
            self._take(self._ingest.poll(now), now)  # waited long enough before this message came
            if m.topic == o.image_topic:
                released = self._ingest.on_image(m.msg, now, _Token(result.frames_in, now, m.msg))
                result.frames_in += 1
            else:
                released = self._handle(m.topic, m.msg, now)
            self._take(released, now)
            self._emit()
            if stop.is_set():
                break
        else:
            if result.stopped is None:
                self._check_seen(bag, seen)
            self._take(self._ingest.flush(), now)
            if not stop.is_set():
                self._advance(None)
        if self._slot is not None:  # interrupted with a frame queued: never inferred
            self._drop(cast(tuple, self._slot.token)[0], Drop(DropReason.BUSY))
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
            what = ", ".join(
                empty + ([] if any(seen[t] for t in pose_topics) else [f"poses ({', '.join(pose_topics)})"])
            )
            raise BagError(f"bag {str(bag.path)!r} has no messages for {what}")

    def _handle(self, topic: str, msg: Any, now: int) -> list[Released]:
        o, ingest = self.options, self._ingest
        if topic == o.camera_info_topic:
            ingest.on_camera_info(msg)
        elif topic == o.gt_depth_topic:
            stamp = stamp_ns(msg.header)
            self._gt[stamp] = msg
            while len(self._gt) > _GT_KEEP:
                self._gt.popitem(last=False)
            self._gt_newest = stamp if self._gt_newest is None else max(self._gt_newest, stamp)
        elif o.pose_from_tf:
            return ingest.on_tf(msg, topic == o.tf_static_topic, now)
        else:
            return ingest.on_pose(msg, now)
        return ingest.poll(now)

    def bad(self, stream: Stream, reason: BadInputReason, text: str) -> None:
        """IngestListener: count a refused non-image message (refused images are counted as drops)."""
        kind = _BAD_STREAMS.get(stream)
        if kind is not None:
            bad = self._result.bad_messages
            bad[kind] = bad.get(kind, 0) + 1

    def clock_reset(self, stream: Stream, back_s: float) -> None:
        """IngestListener: a clock reset (the buffers were cleared; nothing more to do here)."""

    def _drop(self, outcome: FrameOutcome, drop: Drop) -> None:
        outcome.drop = drop
        outcome._gt_done = True
        r = self._result
        r.drops[drop.reason] = r.drops.get(drop.reason, 0) + 1
        key = drop.reason.value + (f"/{drop.detail.value}" if drop.detail is not None else "")
        r.drop_details[key] = r.drop_details.get(key, 0) + 1

    def _take(self, released: list[Released], now: int) -> None:
        """Record the frames the ingest released; run or queue their inference."""
        for frame in released:
            if self._stop.is_set():
                return
            token: _Token = frame.token
            outcome = FrameOutcome(token.index, frame.stamp_ns, token.log_time_ns, image_hw3=frame.image_hw3)
            self._outcomes.append(outcome)
            job = frame.result
            if isinstance(job, Drop):
                self._drop(outcome, job)
                continue
            job = dataclasses.replace(job, token=(outcome, token.msg))
            outcome.neighbour_stamps_ns = tuple(int(n.stamp_ns) for n in job.neighbours)
            if not self.options.realtime:
                self._run(job)
                continue
            self._advance(now)
            if self._slot is None and self._busy_until <= now:
                self._busy_until = now + self._run(job)
            else:
                if self._slot is not None:
                    self._drop(cast(tuple, self._slot.token)[0], Drop(DropReason.BUSY))
                self._slot = job

    def _advance(self, now: int | None) -> None:
        """Realtime: start the pending job whenever the simulated worker is free by ``now`` (None: the end)."""
        while self._slot is not None and (now is None or self._busy_until <= now):
            job, self._slot = self._slot, None
            self._busy_until += self._run(job)

    def _run(self, job: Job) -> int:
        """Infer, publish into the bag; returns the inference wall time in ns."""
        outcome, msg = cast(tuple[FrameOutcome, Any], job.token)
        partial = self._partial
        stored = partial.load(outcome.index, outcome.stamp_ns) if partial is not None else None
        if stored is not None:
            out, elapsed_s = self.pipeline.restore(job, stored[0]), stored[1]
            self._result.resumed += 1
        else:
            t0 = self.clock()
            out = self.pipeline.run(job)
            elapsed_s = self.clock() - t0
            if partial is not None and not self.options.realtime:
                partial.save(outcome.index, outcome.stamp_ns, out.result, elapsed_s)
        outcome.output, outcome.inference_s = out, elapsed_s
        self._result.frames_out += 1
        self._result.inference_s.append(elapsed_s)
        for output, message in output_messages(msg.header, out, self._types):
            self._writer.write(self._out[output], outcome.log_time_ns, message)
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
                outcome.gt_depth_hw = (
                    compressed_depth_to_depth(msg)
                    if is_compressed(msg)
                    else image_to_depth(msg, max_pixels=self.params.max_image_pixels)
                ).copy()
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
