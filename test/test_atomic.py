"""atomic_output: the target appears only when the write succeeds."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from maskmvs_ros.atomic import atomic_output


def test_success_renames_onto_the_target_readable_by_all(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "out.json"
    with atomic_output(target) as tmp:
        assert tmp.parent == target.parent and tmp != target
        tmp.write_text("new")
        assert not target.exists()
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o644
    assert list(target.parent.iterdir()) == [target]


def test_failure_keeps_the_old_file_and_leaves_no_partial(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_output(target, suffix=".png") as tmp:
            assert tmp.suffix == ".png"
            tmp.write_text("half")
            raise RuntimeError("writer failed")
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]
