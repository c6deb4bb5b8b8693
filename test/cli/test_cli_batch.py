"""``maskmvs batch`` against a real local Ray: outputs byte-identical to ``maskmvs replay``, a corrupt bag
recorded, a killed worker's bag retried, ``--resume`` after Ctrl-C; inputs, names and bad arguments.

The Ray tests start a local instance (2 CPUs, bound to 127.0.0.1) per batch; together about a minute.
``maskmvs_ros.cli.batch_engine`` (which imports ray) is never imported here: the batch command sets the
local-only environment before ray is first imported.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from maskmvs_ros.bag import write_sequence_bag
from maskmvs_ros.cli.batch import discover_bags, unique_names
from maskmvs_ros.cli.main import main
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence

MASKMVS = Path(sys.executable).parent / "maskmvs"
FAST = [
    "--method",
    "planesweep",
    "--set",
    "network_height=32",
    "--set",
    "network_width=40",
    "--set",
    "num_planes=12",
    "--set",
    "min_baseline_m=0.05",
    "--device",
    "cpu",
]
REAL = ["--method", "maskmvs", "--set", "min_baseline_m=0.05", "--device", "cpu"]  # the shipped weights, 160x128
GT = ["--gt-depth-topic", "/camera/depth_gt"]
LOOPBACK = {"127.0.0.1", "::ffff:127.0.0.1", "::1"}
TS = get_typestore(Stores.ROS2_JAZZY)


def _bag(path: Path, width: int, height: int, frames: int, seed: int) -> Path:
    cfg = SyntheticConfig(
        width=width, height=height, frames=frames, seed=seed, trajectory="sideways", low_texture_fraction=0.0
    )
    write_sequence_bag(path, list(generate_sequence(cfg)))
    return path


def _as_sqlite3(src: Path, dst: Path) -> Path:
    """The same messages in a sqlite3 (.db3) rosbag2 folder."""
    with AnyReader([src]) as reader, Writer(dst, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connections = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=TS) for c in reader.connections}
        for connection, t, raw in reader.messages():
            writer.write(connections[connection.topic], t, raw)
    return dst


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    """robot1/day/ (rosbag2 mcap), robot2/day/ (rosbag2 sqlite3), both 80x64; cam640.mcap (one file, 640x480);
    broken.mcap (truncated).
    """
    root = tmp_path_factory.mktemp("batch") / "fleet"
    _bag(root / "robot1" / "day", 80, 64, 8, 3)
    (root / "robot2").mkdir()
    _as_sqlite3(_bag(root.parent / "mcap" / "day", 80, 64, 8, 4), root / "robot2" / "day")
    single = _bag(root.parent / "single" / "cam640", 640, 480, 6, 5)
    shutil.copy(single / "cam640.mcap", root / "cam640.mcap")
    data = (root / "robot1" / "day" / "day.mcap").read_bytes()
    (root / "broken.mcap").write_bytes(data[: len(data) // 2])
    return root


@pytest.fixture(scope="module")
def long_bags(tmp_path_factory) -> tuple[Path, Path]:
    """a.mcap (6 frames) and b/ (16 frames), 320x240, and ``maskmvs replay`` of each with the MaskMVS network
    (seconds per bag here: long enough to kill a worker or interrupt the batch mid-bag).
    """
    root = tmp_path_factory.mktemp("long")
    _bag(root / "tmp" / "a", 320, 240, 6, 5)
    (root / "in").mkdir()
    shutil.move(root / "tmp" / "a" / "a.mcap", root / "in" / "a.mcap")
    _bag(root / "in" / "b", 320, 240, 16, 6)
    for name, bag in (("a", root / "in" / "a.mcap"), ("b", root / "in" / "b")):
        assert (
            main(["replay", str(bag), "--out", str(root / "ref" / name), *REAL, "--set", "threads=1", "--quiet"]) == 0
        )
    return root / "in", root / "ref"


def _same_bag(a: Path, b: Path) -> None:
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()) == sorted(["metadata.yaml", f"{a.name}.mcap"])
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), f"{a / name} differs from {b / name}"


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _rows(out: Path) -> dict[str, dict]:
    return {r["name"]: r for r in _summary(out)["bags"]}


def _batch_process(*args: str, ctrl_c: bool = False) -> subprocess.Popen:
    """``maskmvs batch`` in a subprocess; ``ctrl_c``: with SIGINT at its default, as in a terminal.

    A test run started detached (``setsid nohup ... &``) inherits SIGINT ignored; the batch then never
    saw the Ctrl-C (measured: exit 0 with the second bag done), and with SIGINT reset it stops.
    """
    reset = (lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)) if ctrl_c else None
    return subprocess.Popen(
        [str(MASKMVS), "batch", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=reset
    )


def _ray_processes(pid: int) -> dict[psutil.Process, str]:
    """Ray's processes under ``pid`` and their titles (``ray::BagWorker.run`` while a worker replays)."""
    found = {}
    for child in psutil.Process(pid).children(recursive=True):
        try:
            title = (child.cmdline() or [""])[0]
        except psutil.Error:
            continue
        if title.startswith("ray::"):
            found[child] = title
    return found


def _listening(process: psutil.Process) -> list:
    try:
        return [c for c in process.net_connections("inet") if c.status == psutil.CONN_LISTEN]
    except psutil.Error:
        return []


# -- inputs, names, arguments (no Ray) ------------------------------------------------------


def test_inputs_are_searched_recursively_and_named_uniquely(fleet, tmp_path) -> None:
    out = fleet / "depth"  # an output folder inside the input tree is never searched
    (out / "old").mkdir(parents=True)
    (out / "old" / "x.mcap").write_bytes(b"")
    (fleet / ".hidden").mkdir(exist_ok=True)
    (fleet / ".hidden" / "y.mcap").write_bytes(b"")
    try:
        bags = discover_bags([fleet, fleet / "robot1" / "day"], out)
    finally:
        shutil.rmtree(out)
        shutil.rmtree(fleet / ".hidden")
    rel = [str(b.relative_to(fleet)) for b in bags]
    assert rel == ["broken.mcap", "cam640.mcap", "robot1/day", "robot2/day"]  # the repeated input counted once
    assert sorted(p.name for p in bags[3].iterdir()) == ["day.db3", "metadata.yaml"]
    assert unique_names(bags) == ["broken", "cam640", "robot1_day", "robot2_day"]
    twins = [tmp_path / "a" / "run", tmp_path / "b" / "run", tmp_path / "b" / "run.mcap", tmp_path / "solo.db3"]
    assert unique_names(twins) == ["a_run", "b_run", "b_run-2", "solo"]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["MISSING"], "input 'MISSING' does not exist"),
        (["NOTBAG"], "is not a bag"),
        (["EMPTY"], "no bags in it"),
        (["FLEET", "--workers", "0"], "--workers must be >= 1"),
        (["FLEET", "--threads-per-worker", "0"], "--threads-per-worker must be >= 1"),
        (["FLEET", "--resume", "--overwrite"], "exclude each other"),
        (["FLEET", "--address", "not an address"], "--address must be auto"),
        (["FLEET", "--set", "bogus=1"], "unknown parameter"),
        (
            ["FLEET", "--method", "maskmvs", "--weights", "none.safetensors"],
            "--weights 'none.safetensors' does not exist",
        ),
        (["FLEET", "--image-topic", "/camera/pose"], "replay topics must differ"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_and_write_nothing(fleet, tmp_path, capsys, extra, message) -> None:
    (tmp_path / "EMPTY").mkdir()
    (tmp_path / "NOTBAG").write_text("x")
    paths = {
        "MISSING": "MISSING",
        "NOTBAG": str(tmp_path / "NOTBAG"),
        "EMPTY": str(tmp_path / "EMPTY"),
        "FLEET": str(fleet),
    }
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        rc = main(["batch", *FAST[:2], *[paths.get(a, a) for a in extra], "--out", str(tmp_path / "out")])
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("maskmvs batch: error: ") and message in err[0], err
    assert not (tmp_path / "out").exists()


def test_an_earlier_batch_is_not_clobbered(fleet, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"bags": []}')
    assert main(["batch", str(fleet), "--out", str(out), *FAST]) == 2
    assert "pass --resume to skip the finished bags or --overwrite" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == '{"bags": []}' and sorted(os.listdir(out)) == ["summary.json"]


def test_an_address_where_no_cluster_answers_exits_2(fleet, tmp_path) -> None:
    with socket.socket() as probe:  # a free localhost port, closed again: nothing listens there
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    res = subprocess.run(
        [
            str(MASKMVS),
            "batch",
            str(fleet),
            "--out",
            str(tmp_path / "out"),
            "--address",
            f"127.0.0.1:{port}",
            *FAST,
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and f"--address '127.0.0.1:{port}': no Ray cluster answers there" in res.stderr
    assert not (tmp_path / "out").exists()


# -- against a real local Ray -----------------------------------------------------------------


@pytest.mark.timeout(240)
def test_batch_outputs_are_the_bytes_of_replay_and_a_corrupt_bag_is_recorded(fleet, tmp_path, capsys) -> None:
    out, ref = tmp_path / "out", tmp_path / "ref"
    rc = main(
        [
            "batch",
            str(fleet),
            "--out",
            str(out),
            "--workers",
            "2",
            "--threads-per-worker",
            "1",
            *FAST,
            *GT,
            "--preview",
            "--preview-max",
            "1",
        ]
    )
    captured = capsys.readouterr()
    assert rc == 1, captured.err  # one bag failed
    rows = _rows(out)
    assert list(rows) == ["broken", "cam640", "robot1_day", "robot2_day"]
    broken = rows.pop("broken")
    assert (
        broken["status"] == "failed" and "broken.mcap" in broken["error"] and "corrupt or truncated" in broken["error"]
    )
    assert not (out / "broken").exists() and not (out / "broken.metrics.json").exists()
    inputs = {
        "cam640": fleet / "cam640.mcap",
        "robot1_day": fleet / "robot1" / "day",
        "robot2_day": fleet / "robot2" / "day",
    }
    for name, row in rows.items():
        assert row["status"] == "ok" and row["attempts"] == 1 and row["error"] is None
        assert (
            main(
                [
                    "replay",
                    str(inputs[name]),
                    "--out",
                    str(ref / name),
                    *FAST,
                    "--set",
                    "threads=1",
                    *GT,
                    "--metrics",
                    str(ref / f"{name}.metrics.json"),
                    "--quiet",
                ]
            )
            == 0
        )
        _same_bag(out / name, ref / name)
        report = json.loads((ref / f"{name}.metrics.json").read_text())
        batch_report = json.loads((out / f"{name}.metrics.json").read_text())
        assert batch_report.pop("output") == str(out / name) and report.pop("output") == str(ref / name)
        assert batch_report == report
        assert row["frames_in"] == report["frames_in"] and row["frames_out"] == report["frames_out"] > 0
        assert row["dropped"] == sum(report["dropped"].values()) == row["frames_in"] - row["frames_out"]
        assert row["l1_rel"] == pytest.approx(report["l1_rel"]) and row["frames_evaluated"] == row["frames_out"]
        assert (out / f"{name}.preview" / "contact_sheet.png").is_file()
    assert len({r["worker"] for r in rows.values()}) == 2  # both workers took bags
    summary = _summary(out)
    t = summary["totals"]
    assert (t["bags"], t["ok"], t["failed"], t["skipped"], t["pending"]) == (4, 3, 1, 0, 0)
    assert t["frames_in"] == sum(r["frames_in"] for r in rows.values()) == 22 and summary["workers"] == 2
    with (out / "summary.csv").open() as stream:
        table = list(csv.DictReader(stream))
    assert [(r["name"], r["status"], r["frames_out"]) for r in table] == [("broken", "failed", "")] + [
        (n, "ok", str(r["frames_out"])) for n, r in rows.items()
    ]
    assert "total: 4 bags (3 ok, 0 skipped, 1 failed); 22 frames in" in captured.out
    assert "bags: 100%" in captured.err and "frames: 100%" in captured.err and "22/22" in captured.err


@pytest.mark.timeout(240)
def test_a_killed_worker_is_retried_on_another_worker(long_bags, tmp_path) -> None:
    inputs, ref = long_bags
    out = tmp_path / "out"
    proc = _batch_process(str(inputs), "--out", str(out), "--workers", "2", *REAL, "--quiet")
    killed, listening = None, set()
    deadline = time.monotonic() + 200
    while killed is None and proc.poll() is None and time.monotonic() < deadline:
        for p, title in _ray_processes(proc.pid).items():
            try:
                if killed is None and title.startswith("ray::BagWorker.run"):
                    p.kill()  # mid-bag: as soon as its replay has started (a fast machine replays a bag in ~1 s)
                    killed = p.pid
            except psutil.Error:
                continue
        time.sleep(0.02)
    while killed is not None and proc.poll() is None and not listening:
        listening = {c.laddr.ip for q in _ray_processes(proc.pid) for c in _listening(q)}
        time.sleep(0.05)
    stdout, stderr = proc.communicate(timeout=30)
    assert killed is not None, "no worker was caught mid-bag"
    assert proc.returncode == 0, stderr
    rows = _rows(out)
    retried = [r for r in rows.values() if r["attempts"] == 2]
    assert len(retried) == 1 and all(r["status"] == "ok" for r in rows.values()), rows
    assert not retried[0]["worker"].endswith(f":{killed}")  # another worker finished it
    for name in ("a", "b"):
        _same_bag(out / name, ref / name)
    assert not [p for p in out.iterdir() if ".partial" in p.name]
    assert listening and listening <= LOOPBACK, listening  # Ray served on localhost only


@pytest.mark.timeout(240)
def test_resume_after_an_interrupted_batch(long_bags, tmp_path, capsys) -> None:
    inputs, ref = long_bags
    out = tmp_path / "out"
    args = [str(inputs), "--out", str(out), "--workers", "1", *REAL, "--quiet"]
    proc = _batch_process(*args, ctrl_c=True)
    deadline = time.monotonic() + 200
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            if any(r["status"] == "ok" for r in _summary(out)["bags"]):
                proc.send_signal(signal.SIGINT)  # Ctrl-C while the second bag runs
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted; 1 of 2 bags done" in stderr
    first = _summary(out)
    assert first["interrupted"] and [r["status"] for r in first["bags"]] == ["ok", "pending"]
    done_mtime = (out / "a" / "a.mcap").stat().st_mtime_ns
    assert main(["batch", *args[:-1], "--resume"]) == 0
    printed = capsys.readouterr().out
    rows = _rows(out)
    assert rows["a"]["status"] == "skipped" and rows["b"]["status"] == "ok"
    assert rows["a"]["frames_in"] == first["bags"][0]["frames_in"] == 6  # the earlier run's row is kept
    assert (out / "a" / "a.mcap").stat().st_mtime_ns == done_mtime  # not redone
    for name in ("a", "b"):
        _same_bag(out / name, ref / name)
    assert not [p for p in out.iterdir() if ".partial" in p.name]  # what the interrupted bag left is gone
    assert "total: 2 bags (1 ok, 1 skipped, 0 failed)" in printed
