"""The package installs both ways: plain pip (this venv) and colcon (ament_python)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def test_package_xml_is_format3_ament_python_with_exec_depends() -> None:
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "maskmvs_ros"
    assert root.find("export/build_type").text == "ament_python"
    deps = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "sensor_msgs", "geometry_msgs", "nav_msgs", "std_msgs", "diagnostic_msgs"} <= deps


# Third-party modules imported by the installed packages -> their rosdep key (None: a pip install, no key).
ROSDEP_KEYS = {
    "rclpy": "rclpy",
    "rcl_interfaces": "rcl_interfaces",
    "builtin_interfaces": "builtin_interfaces",
    "std_msgs": "std_msgs",
    "sensor_msgs": "sensor_msgs",
    "geometry_msgs": "geometry_msgs",
    "nav_msgs": "nav_msgs",
    "diagnostic_msgs": "diagnostic_msgs",
    "tf2_msgs": "tf2_msgs",
    "numpy": "python3-numpy",
    "cv2": "python3-opencv",
    "yaml": "python3-yaml",
    "tqdm": "python3-tqdm",
    "matplotlib": "python3-matplotlib",
    "psutil": "python3-psutil",
    "torch": "python3-pytorch-pip",
    "rosbags": None,
    "apsw": None,
    "mcap": None,
    "safetensors": None,
    "ray": None,
    "launch": "launch",
    "launch_ros": "launch_ros",
    "ament_index_python": "ament_index_python",
}


def _imported_modules(paths: list[Path]) -> set[str]:
    names = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_package_xml_declares_every_run_dependency_or_documents_the_pip_install() -> None:
    sources = [*REPO.glob("maskmvs_ros/**/*.py"), *REPO.glob("msg_adapters/**/*.py"), *REPO.glob("launch/*.py")]
    third_party = _imported_modules(sources) - set(sys.stdlib_module_names) - {"maskmvs_ros", "msg_adapters"}
    unknown = third_party - set(ROSDEP_KEYS)
    assert not unknown, f"imports without a rosdep key or pip note in this test: {sorted(unknown)}"
    root = ET.parse(REPO / "package.xml").getroot()
    deps = {e.text for e in root.findall("exec_depend")}
    missing = sorted(ROSDEP_KEYS[m] for m in third_party if ROSDEP_KEYS[m] and ROSDEP_KEYS[m] not in deps)
    assert not missing, f"package.xml lacks exec_depend {missing}"
    package_xml, readme = (REPO / "package.xml").read_text(), (REPO / "README.md").read_text()
    pins = {r.split("==")[0].lower(): r for r in (REPO / "requirements.txt").read_text().split() if "==" in r}
    for module in sorted(m for m in third_party if ROSDEP_KEYS[m] is None):
        assert pins[module] in package_xml and pins[module] in readme, (
            f"{module}: document `pip install {pins[module]}`"
        )


def test_params_file_applies_under_any_name_and_namespace() -> None:
    data = yaml.safe_load((REPO / "config" / "maskmvs.yaml").read_text())
    assert list(data) == ["/**"] and "ros__parameters" in data["/**"]


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == name]


def test_launch_file_passes_the_names_the_node_and_setup_use() -> None:
    """launch_ros is not installed here: the launch file is checked as source (syntax, names, arguments)."""
    path = REPO / "launch" / "maskmvs.launch.py"
    tree = ast.parse(path.read_text(), str(path))
    (node,) = _calls(tree, "Node")
    kwargs = {k.arg: k.value for k in node.keywords}
    setup = (REPO / "setup.py").read_text()
    assert ast.literal_eval(kwargs["executable"]) == "maskmvs_node" and '"maskmvs_node = ' in setup
    assert "launch/*.launch.py" in setup and 'PACKAGE = "maskmvs_ros"' in path.read_text()
    remapped = {ast.literal_eval(pair.elts[0]) for pair in kwargs["remappings"].elts}
    assert remapped == {"image", "image/compressed", "camera_info", "pose"}  # the node's input names
    declared = {ast.literal_eval(c.args[0]) for c in _calls(tree, "DeclareLaunchArgument")}
    used = {ast.literal_eval(c.args[0]) for c in _calls(tree, "LaunchConfiguration")}
    assert declared == used == {"namespace", "image", "camera_info", "pose", "params_file", "use_sim_time"}
    params = kwargs["parameters"].elts
    assert ast.literal_eval(params[1].keys[0]) == "use_sim_time"
    assert {"config", "maskmvs.yaml"} <= {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)}


def _pins(name: str) -> set[str]:
    lines = [ln.split("#")[0].strip() for ln in (REPO / name).read_text().splitlines()]
    reqs = [ln for ln in lines if ln]
    assert reqs and all("==" in r for r in reqs), reqs
    return {r.split("==")[0].split("[")[0].lower() for r in reqs}


def test_every_requirement_is_pinned_exactly() -> None:
    names, dev = _pins("requirements.txt"), _pins("requirements-dev.txt")
    assert {"torch", "ros-jazzy-rclpy", "ros-jazzy-common-interfaces", "rosbags", "mcap", "safetensors"} <= names
    assert {"pytest", "pytest-timeout", "psutil", "colcon-common-extensions", "ruff", "mypy"} <= dev
    assert not names & dev, f"pinned twice: {sorted(names & dev)}"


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
        pytest.fail("colcon is not installed in the venv (requirements-dev.txt pins colcon-common-extensions)")
    ws = tmp_path / "ws"
    ws.mkdir()
    (ws / "src").mkdir()
    (ws / "src" / "maskmvs_ros").symlink_to(REPO, target_is_directory=True)
    env = {**os.environ, "COLCON_HOME": str(tmp_path / "colcon_home")}
    res = subprocess.run(
        [str(colcon), "--log-base", "log", "build", "--build-base", "build", "--install-base", "install"],
        cwd=ws,
        capture_output=True,
        text=True,
        timeout=280,
        env=env,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    inst = ws / "install" / "maskmvs_ros"
    assert (inst / "share/ament_index/resource_index/packages/maskmvs_ros").is_file()
    assert (inst / "share/maskmvs_ros/package.xml").is_file()
    assert (inst / "share/maskmvs_ros/config/maskmvs.yaml").is_file()
    assert (inst / "share/maskmvs_ros/config/fastdds_large_images.xml").is_file()
    assert (inst / "share/maskmvs_ros/launch/maskmvs.launch.py").is_file()
    assert (inst / "share/maskmvs_ros/config/planes/paper_hist16.yaml").is_file()
    assert not list(inst.glob("share/maskmvs_ros/**/train_*.yaml"))  # recipes are not installed
    for script in ("maskmvs", "maskmvs_node"):  # what `ros2 run maskmvs_ros <script>` executes
        assert (inst / "lib/maskmvs_ros" / script).is_file()
    site = next(inst.glob("lib/python3*/site-packages"))
    assert (site / "maskmvs_ros" / "core" / "estimator.py").is_file()
    assert (site / "maskmvs_ros" / "msgs" / "image.py").is_file()
    assert (site / "msg_adapters" / "__init__.py").is_file()
    assert (site / "maskmvs_ros" / "weights" / "maskmvs_w025.safetensors").is_file()
    # The installed copy (not the source tree) is what runs from the workspace.
    env_ws = {**os.environ, "PYTHONPATH": str(site)}
    probe = subprocess.run(
        [sys.executable, "-c", "import maskmvs_ros, msg_adapters; print(maskmvs_ros.__file__)"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env_ws,
        timeout=60,
    )
    assert probe.returncode == 0, probe.stderr
    assert Path(probe.stdout.strip()).resolve().is_relative_to(site.resolve())
    run = subprocess.run(
        [str(inst / "lib/maskmvs_ros/maskmvs"), "--help"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env_ws,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
