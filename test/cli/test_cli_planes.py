"""``maskmvs planes``: histogram planes from a folder of depth images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from maskmvs_ros.cli.main import main
from maskmvs_ros.core.planes import load_planes


def _depth_folder(tmp_path: Path) -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(0)
    folder = tmp_path / "depth"
    folder.mkdir()
    all_m = []
    for i in range(3):
        d_m = rng.uniform(1.0, 5.0, size=(40, 50))
        mm = np.round(d_m * 1000).astype(np.uint16)
        mm[0, :5] = 0  # invalid pixels are ignored
        cv2.imwrite(str(folder / f"{i:03d}.png"), mm)
        all_m.append(mm[mm > 0] / 1000.0)
    np.save(folder / "extra.npy", rng.uniform(1.0, 5.0, size=(10, 10)).astype(np.float32))
    return folder, np.concatenate(all_m)


def test_planes_from_png_and_npy_match_the_quantiles(tmp_path: Path) -> None:
    folder, _ = _depth_folder(tmp_path)
    out = tmp_path / "planes.yaml"
    assert main(["planes", str(folder), "--out", str(out), "--scale", "0.001", "--d-max", "6"]) == 0
    planes = load_planes(out)
    theta = 0.1 + 0.9 * np.arange(16) / 16
    # Uniform on [1, 5] m: P^-1(theta) = 1 + 4 theta, within a 6/200 m bin.
    np.testing.assert_allclose(planes, 1.0 + 4.0 * theta, atol=0.06)


def test_planes_refuses_to_clobber_and_bad_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder, _ = _depth_folder(tmp_path)
    out = tmp_path / "planes.yaml"
    out.write_text("keep me")
    assert main(["planes", str(folder), "--out", str(out)]) == 2
    assert out.read_text() == "keep me"
    assert "--overwrite" in capsys.readouterr().err
    assert main(["planes", str(tmp_path / "missing"), "--out", str(tmp_path / "p.yaml")]) == 2
    assert "missing" in capsys.readouterr().err
