"""The frame pipeline shared by the live node and replay (ROS-free).

Per image: associate a camera-to-world pose (pose buffer), resize to network
resolution, pick neighbours from the keyframe buffer, offer the frame as a
keyframe, then (possibly in another thread) estimate depth, average it
with the recent estimates that agree with it (``fusion_frames``,
:class:`~maskmvs_ros.core.fusion.DepthFusion`), drop low-confidence pixels and scale to the published resolution
(``output_resolution``; the default ``paired`` size divides the camera image
by an integer, see :func:`paired_size`). The node and
replay feed it the same decoded inputs, so the same frames and neighbours
give the same depth.
"""

from __future__ import annotations

import enum
import math
import threading
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np

from maskmvs_ros.core.estimator import DepthEstimator, DepthResult
from maskmvs_ros.core.fusion import DepthFusion
from maskmvs_ros.core.geometry.poses import scale_intrinsics
from maskmvs_ros.stream.keyframes import KeyframeBuffer, NoNeighbourReason, ResetReason
from maskmvs_ros.stream.params import NodeParams
from maskmvs_ros.stream.pose_buffer import PoseAddStatus, PoseBuffer, PoseRefusal
from maskmvs_ros.types import PosedImage

__all__ = ["DropReason", "Drop", "Job", "DepthOutput", "DepthPipeline", "paired_size", "pairs_with"]


class DropReason(enum.Enum):
    """Why an input frame produced no depth."""

    BUSY = "busy"  # replaced by a newer frame before inference (latest-frame-only)
    NO_POSE = "no_pose"  # no associable pose (see PoseRefusal detail)
    NO_NEIGHBOURS = "no_neighbours"  # no keyframe qualified (see NoNeighbourReason detail)
    BAD_MESSAGE = "bad_message"  # malformed image / camera_info / pose
    NO_CAMERA_INFO = "no_camera_info"  # no camera_info received yet


@dataclass(frozen=True)
class Drop:
    """A dropped frame: the reason and a finer-grained detail enum, if any."""

    reason: DropReason
    detail: enum.Enum | None = None


@dataclass(frozen=True)
class Job:
    """A frame ready for inference.

    Attributes:
        ref: the reference view at network resolution (pose from the pose buffer).
        neighbours: keyframes chosen as neighbours.
        camera_K_33: intrinsics of the (rectified) input image, px.
        camera_hw: input image size (H, W), px.
        token: opaque caller data (the node keeps the image header here).
        resets: the keyframe buffer's reset count when the job was prepared: a job
            prepared before a reset (tracking loss, jump) is not fused into the new chain
            and does not seed its adaptive planes.
    """

    ref: PosedImage
    neighbours: list[PosedImage]
    camera_K_33: np.ndarray
    camera_hw: tuple[int, int]
    token: object = None
    resets: int = 0


@dataclass(frozen=True)
class DepthOutput:
    """Depth ready to publish.

    Attributes:
        depth_hw: float32 m, NaN where invalid or below ``min_confidence``.
        confidence_hw: float32 in [0, 1].
        dense_depth_hw: float32 m, fused but not confidence-filtered (for metrics).
        K_33: intrinsics (px) of the published resolution.
        result: the estimator's raw result (network resolution).
    """

    depth_hw: np.ndarray
    confidence_hw: np.ndarray
    dense_depth_hw: np.ndarray
    K_33: np.ndarray
    result: DepthResult


def pairs_with(depth_hw: tuple[int, int], camera_hw: tuple[int, int]) -> bool:
    """True when ``depth_hw`` is the camera size divided by one integer (same aspect ratio), px.

    RTAB-Map and depth_image_proc's ``point_cloud_xyzrgb`` refuse any other depth size for a colour image.
    """
    (h, w), (ch, cw) = depth_hw, camera_hw
    return h > 0 and w > 0 and ch % h == 0 and cw % w == 0 and ch // h == cw // w


def paired_size(camera_hw: tuple[int, int], network_hw: tuple[int, int]) -> tuple[int, int]:
    """The camera size divided by the integer nearest the network size (px; ties: the larger map).

    "Nearest" is the sum of the log size ratios over height and width: 640x480 with a 160x128
    network gives 160x120 (divisor 4), 1280x720 gives 160x90 (divisor 8).
    """
    ch, cw = camera_hw
    nh, nw = network_hw
    divisors = [d for d in range(1, math.gcd(ch, cw) + 1) if ch % d == 0 and cw % d == 0]
    best = min(divisors, key=lambda d: (abs(math.log(ch / d / nh)) + abs(math.log(cw / d / nw)), d))
    return ch // best, cw // best


class DepthPipeline:
    """Pose association + keyframes + estimator, with one behaviour for node and replay."""

    def __init__(self, params: NodeParams, estimator: DepthEstimator | None = None) -> None:
        self.params = params
        self.estimator = estimator or DepthEstimator.from_config(params.estimator_config())
        self.poses = PoseBuffer(params.pose_buffer_config())
        self.keyframes = KeyframeBuffer(params.keyframe_config())
        self.median_depth_m: float | None = None  # of the last published (fused) depth, m: baseline_depth_m scaling
        self.fusion = DepthFusion(params.fusion_frames, params.fusion_tolerance) if params.fusion_frames else None
        self._resets_seen = 0  # keyframe resets seen: adaptive planes and fusion restart with them
        self._lock = threading.Lock()

    def update_params(self, params: NodeParams) -> None:
        """Apply live-changeable parameters (confidence threshold, keyframe distances)."""
        with self._lock:
            self.params = params
            self.keyframes.config = params.keyframe_config()

    def add_pose(self, stamp_ns: int, world_T_cam: np.ndarray) -> PoseAddStatus:
        """Store a camera-to-world pose (m) at ``stamp_ns``; a NaN pose marks tracking lost."""
        with self._lock:
            status = self.poses.add(stamp_ns, world_T_cam)
            if status in (PoseAddStatus.NONFINITE, PoseAddStatus.JUMP):
                self.keyframes.reset(
                    ResetReason.NONFINITE_POSE if status is PoseAddStatus.NONFINITE else ResetReason.JUMP
                )
            return status

    def pose_at(self, stamp_ns: int) -> np.ndarray | PoseRefusal:
        """The associated pose at ``stamp_ns`` or the refusal reason."""
        with self._lock:
            found = self.poses.lookup(stamp_ns)
        return cast(np.ndarray, found.world_T_cam) if found.ok else cast(PoseRefusal, found.refusal)

    def prepare(self, stamp_ns: int, image_hw3: np.ndarray, K_33: np.ndarray, token: object = None) -> Job | Drop:
        """Associate, resize, select neighbours and update the keyframes for one frame.

        Every frame with a pose updates the keyframe buffer, whether or not
        it is later dropped as busy.
        """
        pose = self.pose_at(stamp_ns)
        if isinstance(pose, PoseRefusal):
            return Drop(DropReason.NO_POSE, pose)
        view = self.estimator.prepare(PosedImage(image_hw3, K_33, pose, int(stamp_ns)))
        with self._lock:
            n = self.params.num_neighbours
            sel = self.keyframes.select(view.world_T_cam, view.stamp_ns, n, self.median_depth_m)
            self.keyframes.add(view)
        if not sel.neighbours:
            return Drop(DropReason.NO_NEIGHBOURS, sel.reason or NoNeighbourReason.EMPTY)
        return Job(
            view,
            list(sel.neighbours),
            np.asarray(K_33, dtype=np.float64),
            tuple(image_hw3.shape[:2]),
            token,
            self.keyframes.resets,
        )

    def run(self, job: Job) -> DepthOutput:
        """Estimate depth for a prepared job and shape it for publishing."""
        fresh = self._sync_resets(job)
        return self._publishable(job, self.estimator.estimate(job.ref, job.neighbours, advance_planes=fresh), fresh)

    def restore(self, job: Job, result: DepthResult) -> DepthOutput:
        """What :meth:`run` returned for ``job`` when its estimate was ``result``, without the inference.

        The state changes are the same (planes, fusion, median depth): a resumed replay's journaled frames.
        """
        fresh = self._sync_resets(job)
        self.estimator.restore(result, advance_planes=fresh)
        return self._publishable(job, result, fresh)

    def _sync_resets(self, job: Job) -> bool:
        """Restart adaptive planes and fusion after a keyframe reset; whether ``job`` is of the current chain.

        A job prepared before the reset (its estimate is of the old chain) neither seeds the new chain's
        planes nor joins its fusion (it still sets the median depth, as every estimate does). This is read
        once, before the estimate: a reset that lands during it (poses arrive on other threads) leaves the
        job in the old chain, whose planes and fusion the next job's call restarts.
        """
        resets = self.keyframes.resets
        if resets != self._resets_seen:
            self._resets_seen = resets
            self.estimator.reset_planes()
            if self.fusion is not None:
                self.fusion.reset()
        return job.resets == resets

    def _publishable(self, job: Job, result: DepthResult, fresh: bool) -> DepthOutput:
        p = self.params
        dense = result.depth_hw
        if self.fusion is not None and fresh:
            dense = self.fusion.fuse(dense, result.K_33, job.ref.world_T_cam)
        conf = result.confidence_hw
        finite = dense[np.isfinite(dense)]
        if finite.size:
            self.median_depth_m = float(np.median(finite))
        K = result.K_33
        out_hw = {
            "camera": tuple(job.camera_hw),
            "network": tuple(dense.shape),
            "paired": paired_size(job.camera_hw, dense.shape),
        }[p.output_resolution]
        if out_hw != tuple(dense.shape):
            h, w = out_hw
            dense = cv2.resize(dense, (w, h), interpolation=cv2.INTER_NEAREST)
            conf = cv2.resize(conf, (w, h), interpolation=cv2.INTER_NEAREST)
            K = scale_intrinsics(job.camera_K_33, job.camera_hw, out_hw)
        depth = dense.copy()
        depth[~(conf >= p.min_confidence)] = np.nan
        return DepthOutput(depth, conf.astype(np.float32), dense.astype(np.float32), K, result)
