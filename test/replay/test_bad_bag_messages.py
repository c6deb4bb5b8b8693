"""One bad message (or chunk) loses only itself: real bags with truncated, garbage, empty and wrong-type CDR,
a chunk with a CRC mismatch in the middle of the file, and a file cut off mid-chunk.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from replay_helpers import TS, depth_by_stamp, fast_args, frame_messages, read_rosbags

from maskmvs_ros.bag import open_bag
from maskmvs_ros.replay.harness import BadMessage, ReplayHarness, ReplayOptions

BAD_INDEX = 4  # the 5th image of the sequence is the bad one
IMAGE_TOPIC = "/camera/image_raw"


def _replay(params, src: Path, out: Path):
    return ReplayHarness(params, ReplayOptions(gt_depth_topic="/camera/depth_gt")).run(src, out)


def _raw(messages):
    """(topic, log time, msgtype, CDR bytes) of ``frame_messages`` output."""
    return [(topic, t, msgtype, bytes(TS.serialize_cdr(msg, msgtype))) for topic, t, msgtype, msg in messages]


def _write_raw_rosbag2(path: Path, raw, storage: str) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connections = {}
        for topic, t, msgtype, data in raw:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=TS)
            writer.write(connections[topic], t, data)
    return path


def _bad_payload(case: str, good: bytes, other: bytes) -> bytes:
    if case == "truncated":
        return good[:200]
    if case == "garbage":
        return np.random.default_rng(7).integers(0, 256, len(good), dtype=np.uint8).tobytes()
    if case == "zero-length":
        return b""
    return other  # "wrong-type": a PoseStamped's CDR on the image topic


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("case", ["truncated", "garbage", "zero-length", "wrong-type"])
def test_an_undecodable_image_is_skipped_and_nothing_else_is_lost(case, storage, frames, params, tmp_path) -> None:
    raw = _raw(frame_messages(frames))
    images = [i for i, r in enumerate(raw) if r[0] == IMAGE_TOPIC]
    bad_at = images[BAD_INDEX]
    pose = next(r[3] for r in raw if r[0] == "/camera/pose")
    topic, t, msgtype, good = raw[bad_at]
    bad = [*raw[:bad_at], (topic, t, msgtype, _bad_payload(case, good, pose)), *raw[bad_at + 1 :]]
    src = _write_raw_rosbag2(tmp_path / "bad", bad, storage)
    ref = _write_raw_rosbag2(tmp_path / "ref", raw[:bad_at] + raw[bad_at + 1 :], storage)  # the bad message absent
    result = _replay(params, src, tmp_path / "out")
    want = _replay(params, ref, tmp_path / "want")
    assert result.stopped is None
    got_depth, want_depth = (
        depth_by_stamp(read_rosbags(tmp_path / "out")),
        depth_by_stamp(read_rosbags(tmp_path / "want")),
    )
    assert len(want_depth) >= 5
    np.testing.assert_equal(got_depth, want_depth)  # every frame before and after it, byte for byte
    assert result.frames_out == want.frames_out
    if result.undecodable:  # wrong-type / garbage bytes may also decode into an image the adapters refuse
        assert [(b.topic, b.log_time_ns) for b in result.undecodable] == [(IMAGE_TOPIC, t)]
        assert result.bad_messages[BadMessage.UNDECODABLE] == 1
        assert msgtype in result.undecodable[0].reason
    else:
        assert case in ("wrong-type", "garbage") and result.drops
    if case in ("truncated", "zero-length"):
        assert len(result.undecodable) == 1


def _write_chunked_mcap(path: Path, raw) -> Path:
    """A plain mcap (CRCs on, no compression) with small chunks: about one frame per chunk."""
    with path.open("wb") as stream:
        writer = McapWriter(stream, chunk_size=20_000, compression=CompressionType.NONE)
        writer.start(profile="ros2", library="bad-chunk-test")
        channels = {}
        for topic, t, msgtype, data in raw:
            if topic not in channels:
                msgdef, _ = TS.generate_msgdef(msgtype, ros_version=2)
                schema = writer.register_schema(msgtype, "ros2msg", msgdef.encode())
                channels[topic] = writer.register_channel(topic, "cdr", schema)
            writer.add_message(channels[topic], t, data, publish_time=t)
        writer.finish()
    return path


def test_a_chunk_with_a_crc_mismatch_loses_only_its_own_messages(frames, params, tmp_path) -> None:
    raw = _raw(frame_messages(frames))
    src = _write_chunked_mcap(tmp_path / "bad.mcap", raw)
    with src.open("rb") as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 6
    victim = chunks[len(chunks) // 2]
    data = bytearray(src.read_bytes())
    middle = victim.chunk_start_offset + victim.chunk_length // 2
    data[middle : middle + 16] = bytes(16)  # zeroed bytes inside the chunk's records: CRC mismatch
    src.write_bytes(bytes(data))
    lost = [r for r in raw if victim.message_start_time <= r[1] <= victim.message_end_time]
    ref = _write_chunked_mcap(tmp_path / "ref.mcap", [r for r in raw if r not in lost])

    with open_bag(src) as bag:
        kept = [(m.topic, m.log_time_ns) for m in bag.messages()]
        assert len(bag.bad_messages) == 1 and "crc" in bag.bad_messages[0].reason.lower()
    assert kept == sorted(((r[0], r[1]) for r in raw if r not in lost), key=lambda x: x[1])  # before and after kept
    result = _replay(params, src, tmp_path / "out")
    _replay(params, ref, tmp_path / "want")
    assert result.stopped is None and result.bad_messages[BadMessage.UNDECODABLE] == 1
    np.testing.assert_equal(
        depth_by_stamp(read_rosbags(tmp_path / "out")), depth_by_stamp(read_rosbags(tmp_path / "want"))
    )


def test_a_bag_cut_off_mid_chunk_keeps_every_frame_before_the_cut(frames, params, tmp_path) -> None:
    raw = _raw(frame_messages(frames))
    full = _write_chunked_mcap(tmp_path / "full.mcap", raw)
    with full.open("rb") as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    cut_chunk = chunks[-2]
    src = tmp_path / "cut.mcap"
    src.write_bytes(full.read_bytes()[: cut_chunk.chunk_start_offset + cut_chunk.chunk_length // 2])
    ref = _write_chunked_mcap(tmp_path / "ref.mcap", [r for r in raw if r[1] < cut_chunk.message_start_time])
    result = _replay(params, src, tmp_path / "out")
    want = _replay(params, ref, tmp_path / "want")
    assert result.stopped is not None and "corrupt or truncated" in result.stopped
    assert f"byte {cut_chunk.chunk_start_offset}" in result.stopped
    got = depth_by_stamp(read_rosbags(tmp_path / "out"))
    assert len(got) >= 3 and result.frames_out == want.frames_out
    np.testing.assert_equal(got, depth_by_stamp(read_rosbags(tmp_path / "want")))


def test_cli_skips_bad_messages_and_exits_2_keeping_the_output_when_cut_off(frames, tmp_path, capsys) -> None:
    import json

    from maskmvs_ros.cli.main import main

    raw = _raw(frame_messages(frames))
    images = [i for i, r in enumerate(raw) if r[0] == IMAGE_TOPIC]
    raw[images[1]] = (*raw[images[1]][:3], raw[images[1]][3][:200])  # one truncated image early on
    full = _write_chunked_mcap(tmp_path / "full.mcap", raw)
    with full.open("rb") as stream:
        last = max(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    src = tmp_path / "cut.mcap"
    src.write_bytes(full.read_bytes()[: last.chunk_start_offset + 20])
    fast = [*fast_args(), "--quiet"]
    code = main(["replay", str(src), "--out", str(tmp_path / "out"), "--metrics", str(tmp_path / "m.json"), *fast])
    err = capsys.readouterr().err
    assert code == 2 and "corrupt or truncated" in err and "kept" in err
    report = json.loads((tmp_path / "m.json").read_text())
    assert report["stopped"] and report["bad_messages"]["undecodable"] == 1
    assert report["undecodable_messages"][0]["topic"] == IMAGE_TOPIC
    assert report["undecodable_messages"][0]["log_time_ns"] == raw[images[1]][1]
    assert report["frames_out"] >= 2 and len(depth_by_stamp(read_rosbags(tmp_path / "out"))) == report["frames_out"]
