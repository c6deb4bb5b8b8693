"""A killed replay loses nothing: ``maskmvs replay`` processes SIGKILLed at random points leave an
``OUT.partial`` whose mcap reads up to its last complete chunk, a later run refuses it (or a live
one's lock) with one line, and ``--resume`` ends with the bag and metrics bytes of an uninterrupted
run, also when the kill (or a power cut) cut a chunk in the middle.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader

from maskmvs_ros.bag import open_bag, write_sequence_bag
from maskmvs_ros.cli.main import main
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence

ARGS = [
    "--method",
    "planesweep",
    "--device",
    "cpu",
    "--set",
    "threads=1",
    "--quiet",
    "--gt-depth-topic",
    "/camera/depth_gt",
]
SMALL = [*ARGS, "--set", "network_height=96", "--set", "network_width=128"]


def _bag(
    root: Path, width: int, height: int, frames: int, seed: int, trajectory: str = "handheld", fps: float = 10.0
) -> Path:
    cfg = SyntheticConfig(
        width=width, height=height, frames=frames, seed=seed, trajectory=trajectory, fps=fps, noise_sigma=0.02
    )
    path = root / "in"
    write_sequence_bag(path, generate_sequence(cfg))
    return path


def _command(bag: Path, root: Path, args: list[str], *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "maskmvs_ros.cli.main",
        "replay",
        str(bag),
        "--out",
        str(root / "out"),
        "--metrics",
        str(root / "m.json"),
        *args,
        *extra,
    ]


def _outputs(root: Path) -> tuple[bytes, dict]:
    """The bag bytes (mcap + metadata.yaml) and the metrics without the output path."""
    report = json.loads((root / "m.json").read_text())
    report.pop("output")
    return (root / "out" / "out.mcap").read_bytes() + (root / "out" / "metadata.yaml").read_bytes(), report


def _journaled(root: Path) -> int:
    journal = root / "out.partial" / "journal"
    return len(list(journal.glob("*.npz"))) if journal.is_dir() else 0


def _start_and_kill(bag: Path, root: Path, args: list[str], until, live_check=None) -> None:
    """Start a replay in a subprocess, SIGKILL it once ``until(root)`` is true."""
    root.mkdir(exist_ok=True)
    proc = subprocess.Popen(_command(bag, root, args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not until(root):
            assert proc.poll() is None, f"replay ended before the kill: {proc.stderr.read()}"
            assert time.monotonic() < deadline
            time.sleep(0.01)
        if live_check is not None:
            live_check()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL


def _messages(path: Path) -> list[tuple[int, int, bytes]]:
    """(channel id, log time, data) of every message a linear mcap read gets before the file ends or breaks."""
    out = []
    try:
        for record in StreamReader(path.open("rb")).records:
            if isinstance(record, Message):
                out.append((record.channel_id, record.log_time, record.data))
    except Exception:  # noqa: BLE001 - the cut-off end of a killed file
        pass
    return out


def _chunk_spans(path: Path) -> list[tuple[int, int]]:
    """(start, end) byte offsets of the chunk records of an mcap file, read linearly."""
    spans = []
    with path.open("rb") as f:
        reader = StreamReader(f, emit_chunks=True)
        start = f.tell()
        try:
            for record in reader.records:
                end = f.tell()
                if isinstance(record, Chunk):
                    spans.append((start, end))
                start = end
        except Exception:  # noqa: BLE001
            pass
    return spans


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, tuple[bytes, dict], list[tuple[int, int, bytes]]]:
    """A 160x120 bag of 40 frames (about 3 chunks of output), its uninterrupted replay and its messages."""
    root = tmp_path_factory.mktemp("resume")
    bag = _bag(root, 160, 120, 40, seed=3)
    ref = root / "ref"
    done = subprocess.run(_command(bag, ref, SMALL), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return bag, _outputs(ref), _messages(ref / "out" / "out.mcap")


def _resume_and_compare(bag: Path, root: Path, args: list[str], reference: tuple[bytes, dict]) -> str:
    done = subprocess.run(_command(bag, root, args, "--resume"), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "resumed:" in done.stderr
    assert _outputs(root) == reference
    assert not (root / "out.partial").exists()
    return done.stderr


@pytest.mark.parametrize("seed", [0, 1])
def test_sigkill_at_a_random_point_then_resume_gives_the_same_bytes(small, tmp_path, seed) -> None:
    bag, reference, ref_messages = small
    rng = random.Random(seed)
    k = rng.randint(1, 22)
    pause = rng.uniform(0.0, 0.15)

    def until(root: Path) -> bool:
        if _journaled(root) < k:
            return False
        time.sleep(pause)
        return True

    _start_and_kill(bag, tmp_path, SMALL, until)
    partial = tmp_path / "out.partial"
    killed = _messages(partial / "out" / "out.mcap") if (partial / "out" / "out.mcap").exists() else []
    assert killed == ref_messages[: len(killed)]  # what is on disk is a prefix of the full output
    _resume_and_compare(bag, tmp_path, SMALL, reference)


def test_sigkill_between_chunks_leaves_a_valid_mcap(small, tmp_path) -> None:
    bag, reference, ref_messages = small

    def chunk_flushed(root: Path) -> bool:  # the first chunk is on disk: kill at once
        mcap = root / "out.partial" / "out" / "out.mcap"
        return mcap.exists() and len(_chunk_spans(mcap)) >= 1

    _start_and_kill(bag, tmp_path, SMALL, chunk_flushed)
    mcap = tmp_path / "out.partial" / "out" / "out.mcap"
    with mcap.open("rb") as f:  # the standard (seeking) reader, not only a linear scan
        read = [(m.channel_id, m.log_time, m.data) for _, _, m in make_reader(f).iter_messages()]
    assert len(read) >= 4 and read == ref_messages[: len(read)]
    with open_bag(mcap) as partial_bag:
        assert sum(partial_bag.message_counts().values()) == len(read)
    _resume_and_compare(bag, tmp_path, SMALL, reference)


def test_a_chunk_cut_in_the_middle_keeps_the_chunks_before_and_resumes(small, tmp_path) -> None:
    """What a kill inside the write of a chunk (or a power cut) leaves: the file ends inside a chunk."""
    bag, reference, ref_messages = small
    _start_and_kill(bag, tmp_path, SMALL, lambda root: _journaled(root) >= 24)
    mcap = tmp_path / "out.partial" / "out" / "out.mcap"
    spans = _chunk_spans(mcap)
    assert len(spans) >= 2
    start, end = spans[-1]
    before = len(_messages(mcap))
    with mcap.open("r+b") as f:
        f.truncate((start + end) // 2)
    kept = _messages(mcap)
    assert 0 < len(kept) < before and kept == ref_messages[: len(kept)]
    with open_bag(mcap) as cut:
        assert sum(cut.message_counts().values()) == len(kept)  # the chunks before the cut are all there
    _resume_and_compare(bag, tmp_path, SMALL, reference)


def test_left_over_partial_is_refused_without_resume_and_a_live_one_is_never_touched(small, tmp_path, capsys) -> None:
    bag, reference, _ = small
    out = tmp_path / "out"

    def live_check() -> None:  # a second run while the first still writes
        assert main(["replay", str(bag), "--out", str(out), *SMALL, "--resume"]) == 2
        assert "another replay is writing" in capsys.readouterr().err

    _start_and_kill(bag, tmp_path, SMALL, lambda root: _journaled(root) >= 3, live_check)
    journal = sorted(p.name for p in (tmp_path / "out.partial" / "journal").iterdir())
    assert main(["replay", str(bag), "--out", str(out), *SMALL]) == 2
    err = capsys.readouterr().err
    assert "was killed with" in err and "--resume" in err and err.count("\n") == 1
    assert main(["replay", str(bag), "--out", str(out), *SMALL, "--resume", "--set", "num_planes=12"]) == 2
    assert "other settings (params.num_planes)" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "out.partial" / "journal").iterdir()) == journal  # untouched
    _resume_and_compare(bag, tmp_path, SMALL, reference)
    # --overwrite discards a left-over partial and starts over.
    again = tmp_path / "again"
    _start_and_kill(bag, again, SMALL, lambda root: _journaled(root) >= 2)
    done = subprocess.run(_command(bag, again, SMALL, "--overwrite"), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "resumed" not in done.stderr, done.stderr
    assert _outputs(again) == reference


def test_resume_of_a_finished_replay_says_so_in_one_line_and_keeps_it(small, tmp_path, capsys) -> None:
    """A committed OUT (finished, or ended with Ctrl-C) records no settings: exit 2 naming it, nothing touched."""
    bag, reference, _ = small
    done = subprocess.run(_command(bag, tmp_path, SMALL), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "out"
    assert main(["replay", str(bag), "--out", str(out), *SMALL, "--resume"]) == 2
    err = capsys.readouterr().err
    assert f"--resume: output {str(out)!r} is a finished replay" in err and "--overwrite" in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert _outputs(tmp_path) == reference and not (tmp_path / "out.partial").exists()


def test_resume_at_640x480(tmp_path) -> None:
    """The real camera size, the default planesweep network size (320x240)."""
    bag = _bag(tmp_path, 640, 480, 8, seed=5, trajectory="sideways", fps=5.0)
    ref = tmp_path / "ref"
    done = subprocess.run(_command(bag, ref, ARGS), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    reference = _outputs(ref)
    assert reference[1]["frames_out"] >= 4
    run = tmp_path / "run"
    _start_and_kill(bag, run, ARGS, lambda root: _journaled(root) >= 2)
    assert "resumed: " in _resume_and_compare(bag, run, ARGS, reference)
