"""TUM RGB-D reader and converter: the real indexed fr3 cabinet frames and an analytic
standard-layout folder (timestamp association, pose interpolation, drops).
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from maskmvs_ros.bag import open_bag
from maskmvs_ros.cli.main import main
from maskmvs_ros.data.datasets import load_tum
from maskmvs_ros.errors import DataError
from maskmvs_ros.msgs.camera_info import camera_info_to_intrinsics
from maskmvs_ros.msgs.image import image_to_depth
from maskmvs_ros.msgs.pose import pose_to_matrix

FR3_K = [[535.4, 0, 320.1], [0, 539.2, 247.6], [0, 0, 1]]


@pytest.fixture
def cabinet(shared_data: Path) -> Path:
    return shared_data / "tum-fr3-cabinet"


def _gt_line(root: Path, i: int) -> list[str]:
    return (root / "groundtruth.txt").read_text().splitlines()[i].split()


def _rotate(q_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v by the Hamilton unit quaternion q: v + 2w (u x v) + 2 u x (u x v)."""
    q = q_xyzw / np.linalg.norm(q_xyzw)
    u, w = q[:3], q[3]
    return v + 2 * w * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))


def _check_pose_against_line(world_T_cam: np.ndarray, line: list[str]) -> None:
    values = np.array(line[1:8], dtype=np.float64)
    np.testing.assert_array_equal(world_T_cam[:3, 3], values[:3])
    for axis in np.eye(3):
        rotated = _rotate(values[3:], axis)
        np.testing.assert_allclose(world_T_cam[:3, :3] @ axis, rotated, atol=1e-12)


def test_real_indexed_frames(cabinet: Path) -> None:
    frames = list(load_tum(cabinet, frames=slice(0, 3)))
    assert len(frames) == 3
    for i, frame in enumerate(frames):
        line = _gt_line(cabinet, i)
        seconds, fraction = line[0].split(".")
        assert frame.stamp_ns == int(seconds) * 10**9 + int(fraction.ljust(9, "0"))
        np.testing.assert_array_equal(frame.K_33, FR3_K)
        _check_pose_against_line(frame.world_T_cam, line)
        raw = cv2.imread(str(cabinet / "depth" / f"{i:04d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_allclose(frame.depth_hw[raw > 0], raw[raw > 0] / 5000.0, rtol=1e-6)
        assert np.isnan(frame.depth_hw[raw == 0]).all()
        bgr = cv2.imread(str(cabinet / "rgb" / f"{i:04d}.jpg"))
        np.testing.assert_array_equal(frame.image_hw3, bgr[..., ::-1])
    assert len(load_tum(cabinet)) == 58


def test_convert_real_indexed_frames_to_bag(cabinet: Path, tmp_path: Path) -> None:
    out = tmp_path / "cabinet"
    argv = ["convert", "tum", str(cabinet), "--out", str(out), "--frames", "5:8", "--quiet"]
    assert main(argv) == 0
    with open_bag(out) as bag:
        assert set(bag.message_counts().values()) == {3}
        msgs = list(bag.messages())
    stamps = sorted({m.log_time_ns for m in msgs})
    assert stamps == [load_tum(cabinet)[i].stamp_ns for i in (5, 6, 7)]
    info = next(m.msg for m in msgs if m.topic == "/camera/camera_info")
    np.testing.assert_array_equal(camera_info_to_intrinsics(info).K_33, FR3_K)
    pose_6 = next(m.msg for m in msgs if m.topic == "/camera/pose" and m.log_time_ns == stamps[1])
    _check_pose_against_line(pose_to_matrix(pose_6), _gt_line(cabinet, 6))
    depths = {m.log_time_ns: m.msg for m in msgs if m.topic == "/camera/depth_gt"}
    depth_7 = image_to_depth(depths[stamps[2]])
    raw = cv2.imread(str(cabinet / "depth" / "0007.png"), cv2.IMREAD_UNCHANGED)
    r, c = np.argwhere(raw > 0)[5000]
    assert depth_7[r, c] == np.float32(raw[r, c] / 5000.0)


def _yaw_pose_line(t: float) -> str:
    """Groundtruth line at t s: translation (t, 2t, 0) m, yaw t rad about z."""
    return f"{t:.4f} {t:.4f} {2 * t:.4f} 0 0 0 {np.sin(t / 2):.12f} {np.cos(t / 2):.12f}"


def _standard_folder(root: Path) -> None:
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb_stamps = ["10.000000", "10.100000", "10.200000", "10.300000", "12.000000"]
    depth_stamps = ["10.005000", "10.110000", "10.260000", "10.295000", "12.000000"]
    for k, (ts, td) in enumerate(zip(rgb_stamps, depth_stamps)):
        cv2.imwrite(str(root / "rgb" / f"{ts}.png"), np.full((4, 6, 3), k, np.uint8))
        cv2.imwrite(str(root / "depth" / f"{td}.png"), np.full((4, 6), 1000 * (k + 1), np.uint16))
    header = "# timestamp filename\n# file\n# more\n"
    (root / "rgb.txt").write_text(header + "".join(f"{t} rgb/{t}.png\n" for t in rgb_stamps))
    (root / "depth.txt").write_text(header + "".join(f"{t} depth/{t}.png\n" for t in depth_stamps))
    gt = [_yaw_pose_line(t) for t in (9.95, 10.05, 10.15, 10.25, 10.35)]
    header = "# timestamp tx ty tz qx qy qz qw\n"
    (root / "groundtruth.txt").write_text(header + "\n".join(gt) + "\n")


def test_standard_layout_association_and_interpolation(tmp_path: Path, caplog) -> None:
    root = tmp_path / "rgbd_dataset_freiburg3_toy"
    _standard_folder(root)
    with caplog.at_level(logging.WARNING):
        frames = list(load_tum(root))
    assert [f.stamp_ns for f in frames] == [10_000_000_000, 10_100_000_000, 10_300_000_000]
    assert [int(f.image_hw3[0, 0, 0]) for f in frames] == [0, 1, 3]
    assert [float(f.depth_hw[0, 0]) for f in frames] == pytest.approx([0.2, 0.4, 0.8])
    for frame in frames:
        t = frame.stamp_ns / 1e9
        np.testing.assert_allclose(frame.world_T_cam[:3, 3], [t, 2 * t, 0], atol=1e-9)
        yaw = np.arctan2(frame.world_T_cam[1, 0], frame.world_T_cam[0, 0])
        assert yaw == pytest.approx(t - 2 * np.pi * round(t / (2 * np.pi)), abs=1e-9)
        np.testing.assert_array_equal(frame.K_33, FR3_K)
    assert "dropped 1 of 5 rgb frames: no depth image within max_dt_s" in caplog.text
    assert "dropped 1 of 5 rgb frames: no groundtruth pose around the stamp" in caplog.text
    assert len(load_tum(root, max_dt_s=0.07)) == 4  # the 10.2 s frame now finds its depth


def test_standard_layout_needs_intrinsics_when_sensor_unknown(tmp_path: Path) -> None:
    root = tmp_path / "my_capture"
    _standard_folder(root)
    with pytest.raises(DataError, match="--intrinsics"):
        load_tum(root)
    K = np.array([[100.0, 0, 3], [0, 100, 2], [0, 0, 1]])
    np.testing.assert_array_equal(load_tum(root, K_33=K)[0].K_33, K)
    (root / "camera-intrinsics.txt").write_text("200 201 3 2\n")
    np.testing.assert_array_equal(load_tum(root)[0].K_33, [[200, 0, 3], [0, 201, 2], [0, 0, 1]])


def test_bad_tum_folders(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        load_tum(tmp_path / "absent")
    with pytest.raises(DataError, match="no groundtruth.txt"):
        load_tum(tmp_path)
    (tmp_path / "groundtruth.txt").write_text("1.0 0 0 0 0 0 0 1\n")
    with pytest.raises(DataError, match="neither rgb.txt nor an rgb/ folder"):
        load_tum(tmp_path)
    (tmp_path / "rgb").mkdir()
    cv2.imwrite(str(tmp_path / "rgb" / "0000.png"), np.zeros((2, 2, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "rgb" / "0001.png"), np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(DataError, match="0001.png has no line 1 in groundtruth.txt"):
        load_tum(tmp_path)
    (tmp_path / "groundtruth.txt").write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0\n")
    with pytest.raises(DataError, match="groundtruth.txt.* line 2 has 3 fields, expected 8"):
        load_tum(tmp_path)
