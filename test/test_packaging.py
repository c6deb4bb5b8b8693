"""The package installs both ways: plain pip (this venv) and colcon (ament_python)."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def test_package_xml_is_format3_ament_python_with_exec_depends() -> None:
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "maskmvs_ros"
    assert root.find("export/build_type").text == "ament_python"
    deps = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "sensor_msgs", "geometry_msgs", "nav_msgs", "std_msgs", "diagnostic_msgs"} <= deps


def test_every_requirement_is_pinned_exactly() -> None:
    lines = [ln.split("#")[0].strip() for ln in (REPO / "requirements.txt").read_text().splitlines()]
    reqs = [ln for ln in lines if ln]
    assert reqs and all("==" in r for r in reqs), reqs
    names = {r.split("==")[0].split("[")[0].lower() for r in reqs}
    assert {"torch", "ros-jazzy-rclpy", "ros-jazzy-common-interfaces", "rosbags", "mcap", "safetensors"} <= names


def test_pip_console_scripts_exist_and_run() -> None:
    out = subprocess.run([str(BIN / "maskmvs"), "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for cmd in ("demo", "replay", "batch", "convert", "synth", "train", "bench", "planes"):
        assert cmd in out.stdout
    assert (BIN / "maskmvs_node").is_file()


@pytest.mark.timeout(300)
def test_colcon_build_installs_an_ament_python_package(tmp_path: Path) -> None:
    colcon = BIN / "colcon"
    if not colcon.is_file():
        pytest.fail("colcon is not installed in the venv (requirements.txt pins colcon-common-extensions)")
    ws = tmp_path / "ws"
    ws.mkdir()
    (ws / "src").mkdir()
    (ws / "src" / "maskmvs_ros").symlink_to(REPO, target_is_directory=True)
    env = {**os.environ, "COLCON_HOME": str(tmp_path / "colcon_home")}
    res = subprocess.run(
        [str(colcon), "--log-base", "log", "build", "--build-base", "build", "--install-base", "install"],
        cwd=ws, capture_output=True, text=True, timeout=280, env=env,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    inst = ws / "install" / "maskmvs_ros"
    assert (inst / "share/ament_index/resource_index/packages/maskmvs_ros").is_file()
    assert (inst / "share/maskmvs_ros/package.xml").is_file()
    assert (inst / "share/maskmvs_ros/config/maskmvs.yaml").is_file()
    assert (inst / "share/maskmvs_ros/config/planes/paper_hist16.yaml").is_file()
    for script in ("maskmvs", "maskmvs_node"):  # what `ros2 run maskmvs_ros <script>` executes
        assert (inst / "lib/maskmvs_ros" / script).is_file()
    site = next(inst.glob("lib/python3*/site-packages"))
    assert (site / "maskmvs_ros" / "estimator.py").is_file()
    assert (site / "msg_adapters" / "image.py").is_file()
    assert (site / "maskmvs_ros" / "weights" / "maskmvs_w025.safetensors").is_file()
    # The installed copy (not the source tree) is what runs from the workspace.
    env_ws = {**os.environ, "PYTHONPATH": str(site)}
    probe = subprocess.run(
        [sys.executable, "-c", "import maskmvs_ros, msg_adapters; print(maskmvs_ros.__file__)"],
        cwd=tmp_path, capture_output=True, text=True, env=env_ws, timeout=60,
    )
    assert probe.returncode == 0, probe.stderr
    assert Path(probe.stdout.strip()).resolve().is_relative_to(site.resolve())
    run = subprocess.run([str(inst / "lib/maskmvs_ros/maskmvs"), "--help"], cwd=tmp_path, capture_output=True,
                         text=True, env=env_ws, timeout=120)
    assert run.returncode == 0, run.stderr
