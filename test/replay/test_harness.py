"""ReplayHarness: bags of every input kind in, a depth bag out, read back with rosbags and mcap;
determinism, the node's code path, pose waiting, realtime dropping, Ctrl-C.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest
import yaml
from replay_helpers import (
    NET_H,
    NET_W,
    depth_by_stamp,
    frame_messages,
    read_mcap,
    read_rosbags,
    write_plain_mcap,
    write_rosbag2,
)

from maskmvs_ros.bag import INTERRUPTED_KEY, open_bag
from maskmvs_ros.core.geometry.poses import scale_intrinsics
from maskmvs_ros.msgs.flavours import stamp_ns
from maskmvs_ros.msgs.frames import FrameDecoder
from maskmvs_ros.replay.harness import ReplayHarness, ReplayOptions
from maskmvs_ros.stream.pipeline import DepthPipeline, DropReason, Job
from maskmvs_ros.stream.pose_buffer import PoseRefusal

OUT_TOPICS = {
    "/camera/depth/image_rect": "sensor_msgs/msg/Image",
    "/camera/depth/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/confidence/image_rect": "sensor_msgs/msg/Image",
    "/camera/confidence/camera_info": "sensor_msgs/msg/CameraInfo",
}


def _replay(params, src: Path, out: Path, **options):
    outcomes = []
    result = ReplayHarness(params, ReplayOptions(**options)).run(src, out, [outcomes.append])
    return result, outcomes


def test_round_trip_read_back_with_rosbags_and_mcap(seq_bag, params, frames, tmp_path) -> None:
    out = tmp_path / "out"
    result, outcomes = _replay(params, seq_bag, out)
    assert result.frames_in == len(frames) == len(outcomes)
    assert [o.index for o in outcomes] == list(range(len(frames)))
    assert result.frames_out == sum(o.published for o in outcomes) >= 5
    assert result.frames_out + sum(result.drops.values()) == result.frames_in
    with open_bag(out) as bag:
        assert bag.topics() == OUT_TOPICS
    by_rosbags, by_mcap = read_rosbags(out), read_mcap(out)
    K_net = scale_intrinsics(frames[0].K_33, frames[0].image_hw3.shape[:2], (NET_H, NET_W))
    for topic in OUT_TOPICS:
        assert len(by_rosbags[topic]) == len(by_mcap[topic]) == result.frames_out
        for (t_a, a), (t_b, b), o in zip(by_rosbags[topic], by_mcap[topic], [o for o in outcomes if o.published]):
            assert t_a == t_b == o.log_time_ns  # log time = the input image's log time
            assert stamp_ns(a.header) == stamp_ns(b.header) == o.stamp_ns
            assert a.header.frame_id == "camera_optical_frame"
    np.testing.assert_equal(depth_by_stamp(by_rosbags), depth_by_stamp(by_mcap))
    for o in outcomes:
        if o.published:
            np.testing.assert_array_equal(depth_by_stamp(by_rosbags)[o.stamp_ns], o.output.depth_hw)
    _, info = by_rosbags["/camera/depth/camera_info"][0]
    assert (info.height, info.width) == (NET_H, NET_W)
    np.testing.assert_allclose(np.asarray(info.k).reshape(3, 3), K_net, atol=1e-9)
    conf = depth_by_stamp(by_rosbags, "/camera/confidence/image_rect")
    assert all(c.shape == (NET_H, NET_W) and np.all((c >= 0) & (c <= 1)) for c in conf.values())
    metadata = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for entry in metadata["topics_with_message_count"]:
        qos = entry["topic_metadata"]["offered_qos_profiles"]
        assert qos[0]["reliability"] if isinstance(qos, list) else "reliability: reliable" in qos


@pytest.mark.parametrize("kind", ["sqlite3", "rosbag2-mcap", "plain-mcap", "db3-file"])
def test_every_input_kind_gives_the_same_depth(kind, seq_bag, params, frames, tmp_path) -> None:
    messages = frame_messages(frames)
    if kind == "plain-mcap":
        src = write_plain_mcap(tmp_path / "plain.mcap", messages)
    else:
        src = write_rosbag2(tmp_path / "in", messages, "mcap" if kind == "rosbag2-mcap" else "sqlite3")
        src = src / "in.db3" if kind == "db3-file" else src
    _replay(params, src, tmp_path / "out", gt_depth_topic="/camera/depth_gt")
    _replay(params, seq_bag, tmp_path / "ref")
    got, want = depth_by_stamp(read_rosbags(tmp_path / "out")), depth_by_stamp(read_mcap(tmp_path / "ref"))
    assert len(got) >= 5
    np.testing.assert_equal(got, want)


def test_same_input_gives_byte_identical_output(seq_bag, params, tmp_path) -> None:
    for run in ("a", "b"):
        _replay(params, seq_bag, tmp_path / run / "out", copy_inputs=True, gt_depth_topic="/camera/depth_gt")
    for name in ("metadata.yaml", "out.mcap"):
        assert (tmp_path / "a" / "out" / name).read_bytes() == (tmp_path / "b" / "out" / name).read_bytes()


def test_replay_equals_the_node_code_path(seq_bag, params, tmp_path) -> None:
    """The node's steps (FrameDecoder, add_pose, prepare, run), fed directly, give the replay's depth."""
    _replay(params, seq_bag, tmp_path / "out")
    replayed = depth_by_stamp(read_rosbags(tmp_path / "out"))
    decoder, pipeline = FrameDecoder.from_params(params), DepthPipeline(params)
    with open_bag(seq_bag) as bag:
        messages = list(bag.messages(["/camera/image_raw", "/camera/camera_info", "/camera/pose"]))
    by_stamp: dict[int, dict] = {}
    for m in messages:
        by_stamp.setdefault(stamp_ns(m.msg.header), {})[m.topic] = m.msg
    direct = {}
    for stamp, msgs in sorted(by_stamp.items()):  # as a live driver sends them: info, pose, image
        decoder.set_camera_info(msgs["/camera/camera_info"])
        pipeline.add_pose(stamp, decoder.decode_pose(msgs["/camera/pose"]))
        rgb_hw3, K_33 = decoder.decode_image(msgs["/camera/image_raw"])
        job = pipeline.prepare(stamp, rgb_hw3, K_33)
        if isinstance(job, Job):
            direct[stamp] = pipeline.run(job).depth_hw
    assert len(direct) >= 5
    np.testing.assert_equal(replayed, direct)


def test_images_wait_for_a_pose_logged_after_them(frames, params, tmp_path) -> None:
    """Poses stamped and logged 30 ms after their image: the image waits (nearest pose within max_pose_dt_s)."""
    src = write_rosbag2(tmp_path / "late", frame_messages(frames, pose_delay_ns=30_000_000), "mcap")
    waited, _ = _replay(params, src, tmp_path / "waited")
    assert DropReason.NO_POSE not in waited.drops
    assert waited.frames_out >= 5
    hurried, _ = _replay(params.replace(pose_wait_s=0.001), src, tmp_path / "hurried")  # the pose (30 ms) is too late
    assert hurried.drops[DropReason.NO_POSE] == len(frames)
    assert hurried.drop_details == {
        f"no_pose/{PoseRefusal.EMPTY.value}": 1,
        f"no_pose/{PoseRefusal.TOO_NEW.value}": len(frames) - 1,
    }


def test_copy_inputs_copies_every_input_topic(seq_bag, params, tmp_path) -> None:
    _replay(
        params,
        seq_bag,
        tmp_path / "out",
        copy_inputs=True,
        gt_depth_topic="/camera/depth_gt",
        output_namespace="/maskmvs",
    )
    got, src = read_mcap(tmp_path / "out"), read_rosbags(seq_bag)
    assert set(got) == set(src) | {
        "/maskmvs/depth/image_rect",
        "/maskmvs/depth/camera_info",
        "/maskmvs/confidence/image_rect",
        "/maskmvs/confidence/camera_info",
    }
    for topic, messages in src.items():
        assert [t for t, _ in got[topic]] == [t for t, _ in messages]
    np.testing.assert_equal(depth_by_stamp(got, "/camera/depth_gt"), depth_by_stamp(src, "/camera/depth_gt"))


class StepClock:
    """Every call is ``step_s`` later than the previous one: each inference takes ``step_s``."""

    def __init__(self, step_s: float) -> None:
        self.step_s, self.calls = step_s, 0

    def __call__(self) -> float:
        self.calls += 1
        return self.calls * self.step_s


def _simulate_latest_only(ready_ns: list[int], busy_ns: int) -> tuple[list[int], list[int]]:
    """Which frames (ready at these bag times) a one-slot, latest-frame-only worker runs and drops."""
    free_at, slot, ran, dropped = -1, None, [], []
    for t in ready_ns:
        while slot is not None and free_at <= t:
            ran.append(slot)
            slot, free_at = None, free_at + busy_ns
        if slot is None and free_at <= t:
            ran.append(t)
            free_at = t + busy_ns
        else:
            if slot is not None:
                dropped.append(slot)
            slot = t
    return ran + ([slot] if slot is not None else []), dropped


@pytest.mark.parametrize("step_s", [0.0, 0.25])
def test_realtime_drops_frames_while_busy(step_s, seq_bag, params, tmp_path) -> None:
    outcomes = []
    options = ReplayOptions(realtime=True)
    result = ReplayHarness(params, options, clock=StepClock(step_s)).run(seq_bag, tmp_path / "rt", [outcomes.append])
    ready = [o.log_time_ns for o in outcomes if o.drop is None or o.drop.reason is DropReason.BUSY]
    ran, dropped = _simulate_latest_only(ready, int(step_s * 1e9))
    assert [o.log_time_ns for o in outcomes if o.published] == ran
    assert [o.log_time_ns for o in outcomes if o.drop and o.drop.reason is DropReason.BUSY] == dropped
    assert result.drops.get(DropReason.BUSY, 0) == len(dropped)
    if step_s == 0.0:
        assert not dropped
        _replay(params, seq_bag, tmp_path / "det")
        np.testing.assert_equal(
            depth_by_stamp(read_rosbags(tmp_path / "rt")), depth_by_stamp(read_rosbags(tmp_path / "det"))
        )
    else:
        assert len(dropped) >= 2 and len(ran) >= 2


def test_ctrl_c_finishes_the_frame_and_keeps_the_output(seq_bag, params, tmp_path) -> None:
    before = signal.getsignal(signal.SIGINT)
    published = []

    def interrupt_on_second(outcome) -> None:
        if outcome.published:
            published.append(outcome.stamp_ns)
            if len(published) == 2:
                os.kill(os.getpid(), signal.SIGINT)

    result = ReplayHarness(params).run(seq_bag, tmp_path / "out", [interrupt_on_second], handle_sigint=True)
    assert result.interrupted and result.frames_out == 2 and result.frames_in < 10
    assert signal.getsignal(signal.SIGINT) is before
    metadata = yaml.safe_load((tmp_path / "out" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["custom_data"] == {INTERRUPTED_KEY: "true"}
    assert sorted(depth_by_stamp(read_mcap(tmp_path / "out"))) == published


NODE_DOMAIN = int(os.environ["ROS_DOMAIN_ID"])  # the run's own DDS domain (localhost only)


@pytest.mark.timeout(120)
def test_replay_equals_the_live_node_over_dds(seq_bag, params, tmp_path) -> None:
    """maskmvs_node (subprocess) fed the bag's messages over DDS publishes the replay's depth, bit for bit,
    for every frame both produced (same frames in the same order give the same keyframes and neighbours).
    """
    import subprocess
    import sys
    import threading
    import time

    rclpy = pytest.importorskip("rclpy")
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from replay_helpers import FAST, TS
    from sensor_msgs.msg import CameraInfo, Image

    from maskmvs_ros.msgs.image import image_to_depth as to_depth

    _replay(params, seq_bag, tmp_path / "replayed")
    replayed = depth_by_stamp(read_rosbags(tmp_path / "replayed"))

    repo = Path(__file__).resolve().parents[2]
    env = {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(NODE_DOMAIN),
        "PYTHONPATH": os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")]),
        "PYTHONUNBUFFERED": "1",
    }
    cmd = [
        sys.executable,
        "-m",
        "maskmvs_ros.node",
        "--ros-args",
        "--params-file",
        str(repo / "config" / "maskmvs.yaml"),
        "-r",
        "__ns:=/camera",
        "-r",
        "image:=image_raw",
    ]
    for name, value in FAST.items():
        cmd += ["-p", f"{name}:={value}"]
    log = (tmp_path / "node.log").open("wb")
    node = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=log, cwd=repo)
    context = Context()
    rclpy.init(context=context, domain_id=NODE_DOMAIN)
    try:
        me = rclpy.create_node("replay_vs_node", context=context)
        q = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        types = {"/camera/image_raw": Image, "/camera/camera_info": CameraInfo, "/camera/pose": PoseStamped}
        pubs = {topic: me.create_publisher(cls, topic, q) for topic, cls in types.items()}
        received, lock = {}, threading.Lock()

        def on_depth(msg) -> None:
            with lock:
                received[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = to_depth(msg).copy()

        sub = me.create_subscription(Image, "/camera/depth/image_rect", on_depth, q)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(me)
        stop = threading.Event()

        def spin_loop() -> None:
            while not stop.is_set():
                executor.spin_once(timeout_sec=0.05)

        spin = threading.Thread(target=spin_loop, daemon=True)
        spin.start()
        deadline = time.monotonic() + 60
        while not (all(p.get_subscription_count() for p in pubs.values()) and sub.get_publisher_count()):
            assert node.poll() is None, (tmp_path / "node.log").read_text()
            assert time.monotonic() < deadline, "maskmvs_node did not come up"
            time.sleep(0.1)
        time.sleep(0.5)
        with open_bag(seq_bag) as bag:
            messages = list(bag.messages(list(types)))
        by_stamp: dict[int, dict] = {}
        for m in messages:
            by_stamp.setdefault(stamp_ns(m.msg.header), {})[m.topic] = m
        for _stamp, msgs in sorted(by_stamp.items()):  # a driver's order: camera_info, pose, image; 4 Hz
            for topic in ("/camera/camera_info", "/camera/pose", "/camera/image_raw"):
                m = msgs[topic]
                pubs[topic].publish(deserialize_message(bytes(TS.serialize_cdr(m.msg, m.msgtype)), types[topic]))
            time.sleep(0.25)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and len(received) < len(replayed):
            time.sleep(0.1)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout=20)
        except subprocess.TimeoutExpired:
            node.kill()
        log.close()
        if "spin" in locals():
            stop.set()
            spin.join(timeout=5)
            executor.shutdown()
            me.destroy_node()
        rclpy.try_shutdown(context=context)
    with lock:
        live = dict(received)
    common = sorted(set(live) & set(replayed))
    assert set(live) <= set(replayed) and len(common) >= len(replayed) - 1 >= 4, (sorted(live), sorted(replayed))
    for stamp in common:
        np.testing.assert_array_equal(live[stamp], replayed[stamp], err_msg=f"stamp {stamp}")
    assert node.returncode == 0, (tmp_path / "node.log").read_text()
    print(f"live node and replay: {len(common)} of {len(replayed)} depth maps bit-identical")
