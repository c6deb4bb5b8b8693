"""The layers of maskmvs_ros point one way (read from the source with ast; no imports of the checked code).

Base (errors, types, atomic, yamlio) <- core/ <- stream/ <- msgs/ <- bag/, data/, replay/, training/, cli/ <- node.py.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "maskmvs_ros"


def _imports(path: Path, root: Path = REPO, top_level_only: bool = False) -> list[tuple[int, str]]:
    """(line, module) of every import in ``path`` (``from m import n`` gives m and m.n; relative ones resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    package = ".".join(path.relative_to(root).with_suffix("").parts[:-1])
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = []
    for node in nodes:
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            found += [(node.lineno, module)]
            found += [(node.lineno, f"{module}.{alias.name}") for alias in node.names]
    return found


def _violations(folder: str, forbidden: tuple[str, ...]) -> list[str]:
    out = []
    for path in sorted((PACKAGE / folder).rglob("*.py")):
        for line, module in _imports(path):
            if any(module == f or module.startswith(f + ".") for f in forbidden):
                out.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    return out


@pytest.mark.parametrize("folder", ["core", "stream"])
def test_core_and_stream_import_no_ros_messages_or_bags(folder: str) -> None:
    forbidden = ("rclpy", "maskmvs_ros.msgs", "msg_adapters", "maskmvs_ros.bag", "maskmvs_ros.node")
    assert _violations(folder, forbidden) == []


def test_core_imports_nothing_above_it() -> None:
    forbidden = (
        "maskmvs_ros.stream",
        "maskmvs_ros.data",
        "maskmvs_ros.replay",
        "maskmvs_ros.training",
        "maskmvs_ros.cli",
    )
    assert _violations("core", forbidden) == []


def test_msgs_depends_only_on_core_stream_and_the_base() -> None:
    forbidden = (
        "msg_adapters",
        "maskmvs_ros.bag",
        "maskmvs_ros.data",
        "maskmvs_ros.replay",
        "maskmvs_ros.training",
        "maskmvs_ros.cli",
        "maskmvs_ros.node",
        "rclpy",
    )
    assert _violations("msgs", forbidden) == []


def test_nothing_in_the_package_imports_the_public_face() -> None:
    """``msg_adapters`` re-exports ``maskmvs_ros.msgs``; the arrow never points back."""
    assert _violations(".", ("msg_adapters",)) == []


def test_only_the_node_imports_rclpy_at_import_time() -> None:
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path == PACKAGE / "node.py":
            continue
        for line, module in _imports(path, top_level_only=True):
            if module == "rclpy" or module.startswith("rclpy."):
                offenders.append(f"{path.relative_to(REPO)}:{line}")
    assert offenders == []


def test_the_reader_finds_plain_from_relative_and_nested_imports(tmp_path: Path) -> None:
    """The rules above cannot pass vacuously: every import form is seen."""
    probe = tmp_path / "maskmvs_ros" / "core" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text(
        "import rclpy.node\nfrom ..msgs import image\n\n\ndef f():\n    from maskmvs_ros.stream import params\n"
    )
    found = {m for _, m in _imports(probe, tmp_path)}
    assert {"rclpy.node", "maskmvs_ros.msgs", "maskmvs_ros.msgs.image", "maskmvs_ros.stream.params"} <= found
    assert {m for _, m in _imports(probe, tmp_path, top_level_only=True)} == {
        "rclpy.node",
        "maskmvs_ros.msgs",
        "maskmvs_ros.msgs.image",
    }


@pytest.mark.parametrize("module", ["msg_adapters", "maskmvs_ros.msgs", "maskmvs_ros.msgs.tf_buffer"])
def test_importing_light_modules_loads_neither_torch_nor_rclpy(module: str) -> None:
    code = f"import sys, {module}; sys.exit(sorted(m for m in ('torch', 'rclpy') if m in sys.modules) or 0)"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
