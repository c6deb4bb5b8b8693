"""The shared ingest rules (wait for the pose, stamp order, clock resets, outputs), without ROS, on 640x480."""

from __future__ import annotations

import numpy as np
import pytest

from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence
from maskmvs_ros.msgs import (
    BadInputReason,
    FrameDecoder,
    camera_info_from_K,
    compressed_from_rgb,
    image_from_numpy,
    make_header,
    pose_stamped_from_matrix,
    rosbags_types,
)
from maskmvs_ros.msgs.ingest import Ingest, Output, PoseWaitQueue, Stream, output_messages
from maskmvs_ros.stream.params import validate_params
from maskmvs_ros.stream.pipeline import DepthPipeline, Drop, DropReason, Job, paired_size, pairs_with
from maskmvs_ros.stream.pose_buffer import PoseRefusal

MS = 1_000_000
T = rosbags_types()
FAST = {
    "method": "planesweep",
    "device": "cpu",
    "threads": 1,
    "network_height": 120,
    "network_width": 160,
    "min_baseline_m": 0.05,
}


class Recorder:
    """An IngestListener that keeps what it is told."""

    def __init__(self) -> None:
        self.bad_seen: list[tuple[Stream, BadInputReason]] = []
        self.resets: list[Stream] = []

    def bad(self, stream: Stream, reason: BadInputReason, text: str) -> None:
        self.bad_seen.append((stream, reason))

    def clock_reset(self, stream, back_s):
        self.resets.append(stream)


@pytest.fixture(scope="module")
def frames():
    cfg = SyntheticConfig(
        width=640, height=480, frames=6, seed=3, trajectory="sideways", fps=10.0, low_texture_fraction=0.0
    )
    return list(generate_sequence(cfg))


def _ingest(**params):
    p = validate_params({**FAST, **params})
    listener = Recorder()
    return Ingest(p, DepthPipeline(p), FrameDecoder.from_params(p), listener), listener


def _msgs(frame, stamp=None, compressed=False):
    stamp = frame.stamp_ns if stamp is None else stamp
    header = make_header(stamp, "cam", T)
    h, w = frame.image_hw3.shape[:2]
    image = (
        compressed_from_rgb(frame.image_hw3, header, T)
        if compressed
        else image_from_numpy(np.ascontiguousarray(frame.image_hw3), "rgb8", header, T)
    )
    return (
        camera_info_from_K(frame.K_33, w, h, header, T),
        pose_stamped_from_matrix(frame.world_T_cam, make_header(stamp, "map", T), T),
        image,
    )


def test_wait_queue_releases_on_ready_on_timeout_or_when_full() -> None:
    queue = PoseWaitQueue(wait_ns=200 * MS, max_waiting=3)
    queue.push(0, 5000 * MS, "old")
    queue.push(40 * MS, 5100 * MS, "young")
    never = lambda stamp, item: False  # noqa: E731
    assert queue.pop_ready(5199 * MS, never) == []
    assert queue.pop_ready(5200 * MS, never) == ["old"]  # waited out (>= pose_wait_s); the younger one still waits
    for i in range(3):
        queue.push((80 + 40 * i) * MS, 5260 * MS, i)
    assert queue.pop_ready(5270 * MS, never) == ["young"]  # four waiting: the oldest goes at once
    assert queue.pop_ready(5270 * MS, lambda stamp, item: stamp <= 120 * MS) == [0, 1]  # ready, in order
    assert queue.pop_all() == [2] and len(queue) == 0
    with pytest.raises(ValueError, match="max_waiting=0"):
        PoseWaitQueue(wait_ns=1, max_waiting=0)


def test_image_waits_for_its_pose_and_camera_info_that_come_later(frames) -> None:
    """The SLAM case: the pose comes 50 ms (and the camera_info 10 ms) after its image; no frame is lost."""
    ingest, listener = _ingest(pose_wait_s=0.5)
    jobs = 0
    for i, frame in enumerate(frames):
        info, pose, image = _msgs(frame)
        t0 = i * 100 * MS
        assert ingest.on_image(image, t0, token=i) == []  # waits
        assert ingest.poll(t0 + 10 * MS) == []
        ingest.on_camera_info(info)
        assert ingest.poll(t0 + 10 * MS) == []  # camera_info alone is not enough
        released = ingest.on_pose(pose, t0 + 50 * MS)
        assert [r.token for r in released] == [i] and released[0].image_hw3.shape == (480, 640, 3)
        result = released[0].result
        assert isinstance(result, Job) or result.reason is DropReason.NO_NEIGHBOURS, result
        jobs += isinstance(result, Job)
        np.testing.assert_allclose(ingest.pipeline.pose_at(frame.stamp_ns), frame.world_T_cam, atol=1e-9)
    assert jobs >= 2 and listener.bad_seen == [] and ingest.waiting == 0


def test_a_pose_later_than_pose_wait_s_is_too_late(frames) -> None:
    ingest, _ = _ingest(pose_wait_s=0.5)
    info, pose, image = _msgs(frames[0])
    ingest.on_camera_info(info)
    ingest.on_image(image, 0, token="a")
    assert ingest.poll(499 * MS) == []
    (released,) = ingest.poll(500 * MS)
    assert released.result == Drop(DropReason.NO_POSE, PoseRefusal.EMPTY)


def test_stamps_backwards_are_bad_and_a_big_jump_back_is_a_clock_reset(frames) -> None:
    ingest, listener = _ingest(max_gap_s=1.0)
    for i, frame in enumerate(frames[:3]):
        info, pose, image = _msgs(frame)
        ingest.on_camera_info(info)
        ingest.on_pose(pose, i * MS)
        ingest.on_image(image, i * MS, token=i)
    _, _, again = _msgs(frames[1])  # an older stamp, within max_gap_s: refused, in order
    (released,) = ingest.on_image(again, 10 * MS, token="again")
    assert released.result == Drop(DropReason.BAD_MESSAGE, BadInputReason.STAMP_BACKWARDS)
    assert listener.bad_seen == [(Stream.IMAGE, BadInputReason.STAMP_BACKWARDS)]
    assert len(ingest.pipeline.keyframes) > 0
    _, _, looped = _msgs(frames[0], stamp=frames[2].stamp_ns - 5 * 10**9)  # back 5 s: the bag looped
    ingest.on_image(looped, 20 * MS, token="looped")
    assert listener.resets == [Stream.IMAGE] and ingest.clock_resets == 1
    assert len(ingest.pipeline.keyframes) == 0 and ingest.pipeline.poses.newest_stamp_ns is None


def test_compressed_image_decodes_like_the_raw_one(frames) -> None:
    ingest, _ = _ingest()
    info, pose, image = _msgs(frames[0], compressed=True)
    ingest.on_camera_info(info)
    ingest.on_image(image, 0, token=0)
    (released,) = ingest.on_pose(pose, 1)
    err = np.abs(released.image_hw3.astype(int) - frames[0].image_hw3.astype(int))
    assert released.image_hw3.shape == (480, 640, 3) and err.mean() < 4.0, err.mean()  # JPEG q90


@pytest.mark.parametrize(
    ("camera_hw", "network_hw", "want_hw"),
    [
        ((480, 640), (128, 160), (120, 160)),
        ((720, 1280), (128, 160), (90, 160)),
        ((480, 640), (240, 320), (240, 320)),
        ((64, 80), (32, 40), (32, 40)),
        ((481, 641), (128, 160), (481, 641)),
    ],
)
def test_paired_size_divides_the_camera_image(camera_hw, network_hw, want_hw) -> None:
    got = paired_size(camera_hw, network_hw)
    assert got == want_hw and pairs_with(got, camera_hw)


def test_pairing_rule_refuses_other_sizes() -> None:
    assert not pairs_with((128, 160), (480, 640))  # 3.75 vs 4: RTAB-Map / point_cloud_xyzrgb refuse it
    assert not pairs_with((120, 320), (480, 640))  # integer, but another aspect ratio
    assert pairs_with((120, 160), (480, 640)) and pairs_with((480, 640), (480, 640))


def test_default_output_pairs_and_every_map_has_its_camera_info(frames) -> None:
    ingest, _ = _ingest(output_resolution="paired", network_height=128, network_width=160)
    outputs = []
    for i, frame in enumerate(frames):
        info, pose, image = _msgs(frame)
        ingest.on_camera_info(info)
        ingest.on_image(image, i, token=i)
        for released in ingest.on_pose(pose, i):
            if isinstance(released.result, Job):
                outputs.append((released, ingest.pipeline.run(released.result)))
    assert outputs
    for released, out in outputs:
        header = make_header(released.stamp_ns, "cam", T)
        msgs = dict(output_messages(header, out, T, points=True))
        assert set(msgs) == set(Output)
        depth, info = msgs[Output.DEPTH], msgs[Output.DEPTH_INFO]
        assert (depth.height, depth.width) == (info.height, info.width) == (120, 160)
        assert pairs_with((depth.height, depth.width), (480, 640))
        assert msgs[Output.CONFIDENCE_INFO] is info and msgs[Output.POINTS].width == 160
        for msg in msgs.values():
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (
                header.stamp.sec,
                header.stamp.nanosec,
                "cam",
            )
        K_want = frames[0].K_33 * np.array([[0.25], [0.25], [1.0]])
        K_want[0, 2], K_want[1, 2] = (
            (frames[0].K_33[0, 2] + 0.5) * 0.25 - 0.5,
            (frames[0].K_33[1, 2] + 0.5) * 0.25 - 0.5,
        )
        np.testing.assert_allclose(np.asarray(info.k).reshape(3, 3), K_want, atol=1e-9)


def test_a_flood_of_malformed_images_does_not_push_a_waiting_image_out_before_its_pose(frames) -> None:
    """Malformed images are refused on arrival and do not count against the queue's max_waiting (16)."""
    from maskmvs_ros.msgs.ingest import MAX_WAITING

    ingest, listener = _ingest(pose_wait_s=0.5)
    frame = frames[0]
    info, pose, image = _msgs(frame)
    ingest.on_camera_info(info)
    assert ingest.on_image(image, 0, token="good") == []
    released = []
    for k in range(3 * MAX_WAITING):  # truncated 640x480 rgb8 images, stamped after the good one
        bad = image_from_numpy(
            np.zeros((480, 640, 3), np.uint8), "rgb8", make_header(frame.stamp_ns + k + 1, "cam", T), T
        )
        bad.data = bad.data[:12]
        released += ingest.on_image(bad, (k + 1) * MS, token=k)
    assert released == [] and len(listener.bad_seen) == 3 * MAX_WAITING
    assert set(listener.bad_seen) == {(Stream.IMAGE, BadInputReason.TRUNCATED_DATA)}
    released = ingest.on_pose(pose, 60 * MS)  # the pose comes: the good image first, then the refused ones
    assert [r.token for r in released] == ["good", *range(3 * MAX_WAITING)]
    assert released[0].result.reason is DropReason.NO_NEIGHBOURS  # it had its pose (the first frame: no neighbour)
    assert all(r.result == Drop(DropReason.BAD_MESSAGE, BadInputReason.TRUNCATED_DATA) for r in released[1:])
