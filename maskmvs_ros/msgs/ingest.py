"""The ingest rules shared by the live node and replay (ROS-free): inputs in, frames ready for inference out.

:class:`Ingest` owns, for one camera, what happens between a message arriving and a frame reaching
:meth:`DepthPipeline.prepare`, so the node (wall time) and replay (bag log time) behave alike:

- **The wait rule.** An image waits in a FIFO until it is *ready*: a CameraInfo has arrived and a pose
  at or after its stamp has been seen (``pose_source: topic``), or every TF edge from ``world_frame``
  to the image's ``frame_id`` has a sample at or after it (``tf``), so its pose is interpolated rather
  than the nearest older one. It leaves unready once it has waited ``pose_wait_s`` seconds on the
  caller's clock (``now - arrival >= pose_wait_s``), or when more than ``max_waiting`` images wait.
  The oldest holds the younger ones, so frames leave in arrival order.
- **Stamp order.** Image stamps must increase, pose stamps must not decrease; a stamp that goes back
  is a bad message (``STAMP_BACKWARDS``), unless it goes back by more than ``max_gap_s``: then it is a
  clock reset (bag loop, restarted driver) that clears the pose buffer, the TF buffer, the keyframes
  and the waiting images.
- **Counting.** Bad messages go to the listener's :meth:`IngestListener.bad`; every image leaves as
  one :class:`Released` whose ``result`` is a :class:`Job` or a :class:`Drop` with its reason.
- **Outputs.** :func:`output_messages` builds the depth, confidence (each with a sibling
  ``camera_info``) and points messages with the input image's header, and :class:`Output` names their
  topics (``depth/image_rect`` + ``depth/camera_info``, as image_transport and depth_image_proc pair them).

Times are int nanoseconds: header stamps, and ``now_ns`` / arrival on the caller's monotonic clock.

Example::

    ingest = Ingest(params, pipeline, FrameDecoder.from_params(params), listener)
    ingest.on_camera_info(info_msg)
    released = ingest.on_image(image_msg, now_ns, token="frame 0")   # [] while it waits
    released += ingest.on_pose(pose_msg, now_ns)                      # the image leaves with its Job
    released += ingest.poll(now_ns)                                   # and any whose wait is over
"""

from __future__ import annotations

import collections
import enum
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, cast

import numpy as np

from maskmvs_ros.errors import MaskMVSError
from maskmvs_ros.msgs.camera_info import camera_info_from_K
from maskmvs_ros.msgs.errors import AdapterError, BadInputReason
from maskmvs_ros.msgs.flavours import MessageTypes, stamp_ns
from maskmvs_ros.msgs.frames import FrameDecoder, NoCameraInfoError, StampCheck, StampOrder, is_tracking_loss
from maskmvs_ros.msgs.image import depth_to_image, image_from_numpy
from maskmvs_ros.msgs.pointcloud import depth_to_pointcloud
from maskmvs_ros.msgs.tf_buffer import TfBuffer
from maskmvs_ros.stream.keyframes import ResetReason
from maskmvs_ros.stream.params import NodeParams
from maskmvs_ros.stream.pipeline import DepthOutput, DepthPipeline, Drop, DropReason, Job
from maskmvs_ros.stream.pose_buffer import PoseRefusal

__all__ = [
    "Stream",
    "Output",
    "Released",
    "IngestListener",
    "PoseWaitQueue",
    "Ingest",
    "MAX_WAITING",
    "output_messages",
]

MAX_WAITING = 64
"""Images waiting for their pose at most (more release the oldest at once)."""


class Stream(enum.Enum):
    """The input streams of one camera."""

    IMAGE = "image"
    CAMERA_INFO = "camera_info"
    POSE = "pose"
    TF = "tf"


class Output(enum.Enum):
    """Output topics, relative to the node's (or replay's) namespace."""

    DEPTH = "depth/image_rect"  # 32FC1 m, NaN invalid
    DEPTH_INFO = "depth/camera_info"  # K of the depth image
    CONFIDENCE = "confidence/image_rect"  # 32FC1 in [0, 1]
    CONFIDENCE_INFO = "confidence/camera_info"
    POINTS = "depth/points"  # PointCloud2 XYZ, optical frame (publish_points)


@dataclass(frozen=True)
class Released:
    """An image that left the ingest.

    It carries the caller's ``token``, its decoded RGB (None if it was not decoded) and a :class:`Job` for
    inference or the :class:`Drop` that ended it.
    """

    token: Any
    stamp_ns: int
    image_hw3: np.ndarray | None
    result: Job | Drop


class IngestListener(Protocol):
    """What :class:`Ingest` reports besides released frames."""

    def bad(self, stream: Stream, reason: BadInputReason, text: str) -> None:
        """A refused message of ``stream`` (a refused image is also released as a Drop)."""

    def clock_reset(self, stream: Stream, back_s: float) -> None:
        """``stream``'s stamps jumped back by ``back_s`` (> max_gap_s) s: the buffers were cleared."""


@dataclass(frozen=True)
class _Entry:
    stamp_ns: int
    arrival_ns: int
    item: Any
    counted: bool


class PoseWaitQueue:
    """FIFO of items (images) waiting until ``ready(item)``, for at most ``wait_ns`` on the caller's clock.

    Args:
        wait_ns: longest wait of one item, ns (``now - arrival >= wait_ns`` releases it).
        max_waiting: more counted items than this waiting releases the oldest at once (items pushed
            with ``counted=False``, refused images that only keep their place in the order, do not
            count: a flood of them cannot push a good image out before its pose).
    """

    def __init__(self, wait_ns: int, max_waiting: int = MAX_WAITING) -> None:
        if int(wait_ns) <= 0 or int(max_waiting) < 1:
            raise ValueError(f"PoseWaitQueue wait_ns={wait_ns} must be > 0 and max_waiting={max_waiting} >= 1")
        self.wait_ns = int(wait_ns)
        self.max_waiting = int(max_waiting)
        self._entries: collections.deque[_Entry] = collections.deque()
        self._counted = 0

    def __len__(self) -> int:
        return len(self._entries)

    def push(self, stamp_ns: int, arrival_ns: int, item: Any, counted: bool = True) -> None:
        """Queue ``item`` (stamped ``stamp_ns``, arrived at ``arrival_ns``)."""
        self._entries.append(_Entry(int(stamp_ns), int(arrival_ns), item, counted))
        self._counted += counted

    def pop_ready(self, now_ns: int, ready: Callable[[int, Any], bool]) -> list[Any]:
        """Remove and return, oldest first, the items for which ``ready(stamp_ns, item)`` or whose wait is over."""
        out = []
        while self._entries:
            head = self._entries[0]
            if (
                self._counted <= self.max_waiting
                and now_ns - head.arrival_ns < self.wait_ns
                and not ready(head.stamp_ns, head.item)
            ):
                break
            self._counted -= self._entries.popleft().counted
            out.append(head.item)
        return out

    def pop_all(self) -> list[Any]:
        """Remove and return every item, oldest first."""
        out = [e.item for e in self._entries]
        self._entries.clear()
        self._counted = 0
        return out


@dataclass(frozen=True)
class _Waiting:
    msg: Any
    stamp_ns: int
    token: Any
    drop: Drop | None  # decided on arrival (stamp backwards): released in order, never decoded


class Ingest:
    """One camera's ingest rules (see the module docstring).

    Args:
        params: node parameters (``pose_wait_s``, ``max_gap_s``, ``max_pose_dt_s``).
        pipeline: the pipeline frames are prepared with (its pose buffer and keyframes).
        decoder: the image / CameraInfo / pose decoder.
        listener: gets bad messages and clock resets.
        tf_world: world frame: take poses from TF (:meth:`on_tf`) instead of pose messages.
        max_waiting: images waiting at most.
    """

    def __init__(
        self,
        params: NodeParams,
        pipeline: DepthPipeline,
        decoder: FrameDecoder,
        listener: IngestListener,
        tf_world: str | None = None,
        max_waiting: int = MAX_WAITING,
    ) -> None:
        self.pipeline, self.decoder, self.listener = pipeline, decoder, listener
        self.tf_world = tf_world
        self.tf = TfBuffer(max_dt_s=params.max_pose_dt_s) if tf_world else None
        self._queue = PoseWaitQueue(int(round(params.pose_wait_s * 1e9)), max_waiting)
        self._stamps = {
            Stream.IMAGE: StampOrder(params.max_gap_s, strict=True),
            Stream.POSE: StampOrder(params.max_gap_s, strict=False),
        }
        self.newest_pose_ns: int | None = None
        """Newest pose stamp seen (tracking losses included), ns."""
        self.clock_resets = 0

    @property
    def waiting(self) -> int:
        """Images waiting now."""
        return len(self._queue)

    @property
    def has_pose(self) -> bool:
        """True once a pose (or a TF transform) arrived."""
        return self.newest_pose_ns is not None or (self.tf is not None and bool(self.tf.frames))

    # -- inputs -------------------------------------------------------------------------------------

    def on_camera_info(self, msg: Any) -> bool:
        """Use ``msg`` for the images that leave from now on; True when the calibration changed."""
        changes = self.decoder.camera_info_changes
        try:
            self.decoder.set_camera_info(msg)
        except AdapterError as err:
            self.listener.bad(Stream.CAMERA_INFO, err.reason, str(err))
            return False
        return self.decoder.camera_info_changes != changes

    def on_pose(self, msg: Any, now_ns: int) -> list[Released]:
        """A pose message (``world_T_cam`` after the extrinsic); a non-finite one marks tracking lost."""
        stamp = stamp_ns(msg.header)
        try:
            world_T_cam = self.decoder.decode_pose(msg)
        except AdapterError as err:
            self.listener.bad(Stream.POSE, err.reason, str(err))
            return self.poll(now_ns)
        released: list[Released] = []
        if is_tracking_loss(world_T_cam):  # a barrier in the pose timeline; the keyframes are reset
            self.listener.bad(
                Stream.POSE,
                BadInputReason.NONFINITE_POSE,
                f"position at {stamp} ns is not finite; tracking lost, keyframes reset",
            )
        elif not self._stamp_ok(Stream.POSE, stamp, released):
            return released + self.poll(now_ns)
        self.pipeline.add_pose(stamp, world_T_cam)
        self.newest_pose_ns = stamp if self.newest_pose_ns is None else max(self.newest_pose_ns, stamp)
        return released + self.poll(now_ns)

    def on_tf(self, msg: Any, static: bool, now_ns: int) -> list[Released]:
        """A ``tf2_msgs/TFMessage`` from ``/tf`` (or ``/tf_static`` with ``static``)."""
        if self.tf is None:
            return self.poll(now_ns)
        errors = self.tf.errors
        self.tf.add_message(msg, static=static)
        if self.tf.errors != errors:
            self.listener.bad(
                Stream.TF,
                BadInputReason.BAD_QUATERNION,
                f"{self.tf.errors - errors} transform(s) refused (no frame id or bad rotation)",
            )
        return self.poll(now_ns)

    def on_image(self, msg: Any, now_ns: int, token: Any = None) -> list[Released]:
        """Queue an image (Image or CompressedImage); frames that became ready are returned."""
        stamp = stamp_ns(msg.header)
        released: list[Released] = []
        drop = (
            None
            if self._stamp_ok(Stream.IMAGE, stamp, released)
            else Drop(DropReason.BAD_MESSAGE, BadInputReason.STAMP_BACKWARDS)
        )
        if drop is None:
            try:
                self.decoder.check_image(msg)  # malformed: refused now, so it never waits for a pose
            except AdapterError as err:
                self.listener.bad(Stream.IMAGE, err.reason, str(err))
                drop = Drop(DropReason.BAD_MESSAGE, err.reason)
        waiting = _Waiting(msg if drop is None else None, stamp, token, drop)
        self._queue.push(stamp, now_ns, waiting, counted=drop is None)
        return released + self.poll(now_ns)

    def poll(self, now_ns: int) -> list[Released]:
        """Release, in order, the images that are ready or have waited ``pose_wait_s``."""
        return [self._release(w) for w in self._queue.pop_ready(int(now_ns), self._ready)]

    def flush(self) -> list[Released]:
        """Release every waiting image (the end of a bag)."""
        return [self._release(w) for w in self._queue.pop_all()]

    # -- rules --------------------------------------------------------------------------------------

    def _ready(self, stamp: int, waiting: _Waiting) -> bool:
        if waiting.drop is not None:
            return True
        if not self.decoder.has_camera_info:
            return False  # its CameraInfo may come right after it
        if self.tf is not None:
            return self.tf.ready(cast(str, self.tf_world), waiting.msg.header.frame_id, stamp)
        return self.newest_pose_ns is not None and self.newest_pose_ns >= stamp

    def _stamp_ok(self, stream: Stream, stamp: int, released: list[Released]) -> bool:
        """False (reported as bad) for a stamp going backwards.

        A jump back by more than max_gap_s resets (the cleared frames are appended to ``released``).
        """
        order = self._stamps[stream]
        last = order.last_ns
        check = order.check(stamp)
        if check is StampCheck.BACKWARDS:
            self.listener.bad(
                stream, BadInputReason.STAMP_BACKWARDS, f"stamp {stamp} ns is not after the previous {last} ns"
            )
            return False
        if check is StampCheck.CLOCK_RESET:
            self.clock_resets += 1
            self.listener.clock_reset(stream, (cast(int, last) - stamp) * 1e-9)
            self.pipeline.poses.clear()
            self.pipeline.keyframes.reset(ResetReason.GAP)
            if self.tf is not None:
                self.tf.clear_dynamic()
            self.newest_pose_ns = None
            for other, other_order in self._stamps.items():
                if other is not stream:
                    other_order.clear()
            released += [
                Released(w.token, w.stamp_ns, None, w.drop or Drop(DropReason.NO_POSE, PoseRefusal.TRACKING_LOST))
                for w in self._queue.pop_all()
            ]
        return True

    def _release(self, waiting: _Waiting) -> Released:
        """Decode, look up the TF pose, prepare: the Job or the Drop of one image."""
        msg, stamp, token = waiting.msg, waiting.stamp_ns, waiting.token
        if waiting.drop is not None:
            return Released(token, stamp, None, waiting.drop)
        try:
            rgb_hw3, K_33 = self.decoder.decode_image(msg)
        except NoCameraInfoError:
            return Released(token, stamp, None, Drop(DropReason.NO_CAMERA_INFO))
        except AdapterError as err:
            self.listener.bad(Stream.IMAGE, err.reason, str(err))
            return Released(token, stamp, None, Drop(DropReason.BAD_MESSAGE, err.reason))
        if self.tf is not None:
            found = self.tf.lookup(cast(str, self.tf_world), msg.header.frame_id, stamp)
            if not found.ok:
                return Released(token, stamp, rgb_hw3, Drop(DropReason.NO_POSE, found.refusal))
            self.pipeline.add_pose(stamp, cast(np.ndarray, found.target_T_source))
        try:
            result = self.pipeline.prepare(stamp, rgb_hw3, K_33, token=token)
        except MaskMVSError as err:  # e.g. a K that does not fit the image
            self.listener.bad(Stream.IMAGE, BadInputReason.BAD_INTRINSICS, str(err))
            result = Drop(DropReason.BAD_MESSAGE, BadInputReason.BAD_INTRINSICS)
        return Released(token, stamp, rgb_hw3, result)


def output_messages(
    header: Any, out: DepthOutput, types: MessageTypes, points: bool = False
) -> list[tuple[Output, Any]]:
    """The messages of one depth result, each with ``header`` (stamp and frame_id of the input image).

    Depth and confidence get a sibling CameraInfo with the K (px) and size of the published maps;
    ``points`` adds the organised XYZ cloud (m, optical frame).
    """
    h, w = out.depth_hw.shape
    info = camera_info_from_K(out.K_33, w, h, header, types)
    msgs = [
        (Output.DEPTH, depth_to_image(out.depth_hw, header, types)),
        (Output.DEPTH_INFO, info),
        (
            Output.CONFIDENCE,
            image_from_numpy(np.ascontiguousarray(out.confidence_hw, np.float32), "32FC1", header, types),
        ),
        (Output.CONFIDENCE_INFO, info),
    ]
    if points:
        msgs.append((Output.POINTS, depth_to_pointcloud(out.depth_hw, out.K_33, header, types)))
    return msgs
