"""7-Scenes reader and converter, against the real redkitchen frames and small analytic folders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from maskmvs_ros.bag import open_bag
from maskmvs_ros.cli.main import main
from maskmvs_ros.data.datasets import load_sevenscenes
from maskmvs_ros.errors import DataError
from maskmvs_ros.msgs.camera_info import camera_info_to_intrinsics
from maskmvs_ros.msgs.image import image_to_depth
from maskmvs_ros.msgs.pose import pose_to_matrix


@pytest.fixture
def kitchen(shared_data: Path) -> Path:
    return shared_data / "7scenes-redkitchen"


# The folder is registered to the colour camera (data README, 2026-12-16): colour K, no distortion.
COLOUR_FX = 521.9525946512703740
COLOUR_K = [[COLOUR_FX, 0, 320], [0, COLOUR_FX, 240], [0, 0, 1]]


def _png(path: Path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def test_real_frames_values(kitchen: Path) -> None:
    frames = list(load_sevenscenes(kitchen, frames=slice(10, 13)))
    assert len(frames) == 3
    for number, frame in zip((10, 11, 12), frames):
        stem = kitchen / f"frame-{number:06d}"
        assert frame.stamp_ns == 1_000_000_000 + round(number * 1e9 / 30)
        np.testing.assert_allclose(frame.K_33, COLOUR_K, rtol=1e-12)
        # the file's rotations are off orthonormal by ~3e-4; the reader projects them
        np.testing.assert_allclose(frame.world_T_cam, np.loadtxt(f"{stem}.pose.txt"), atol=1e-3)
        R = frame.world_T_cam[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        bgr = cv2.imread(f"{stem}.color.jpg")
        np.testing.assert_array_equal(frame.image_hw3, bgr[..., ::-1])
        raw = _png(Path(f"{stem}.depth.png"))
        valid = (raw > 0) & (raw < 65535)
        assert frame.depth_hw.dtype == np.float32 and frame.depth_hw.shape == (480, 640)
        np.testing.assert_allclose(frame.depth_hw[valid], raw[valid] / 1000.0, rtol=1e-6)
        assert np.isnan(frame.depth_hw[~valid]).all() and (~valid).any()


def test_downscaling_scales_K_and_takes_nearest_depth(kitchen: Path) -> None:
    sequence = load_sevenscenes(kitchen, frames=slice(0, 1), size=(240, 320))
    frame = sequence[0]
    assert frame.image_hw3.shape == (240, 320, 3) and frame.depth_hw.shape == (240, 320)
    # cv2.resize pixel-centre geometry: cx' = (cx + 0.5) * s - 0.5
    half = COLOUR_FX / 2
    np.testing.assert_allclose(frame.K_33, [[half, 0, 159.75], [0, half, 119.75], [0, 0, 1]], rtol=1e-12)
    raw = _png(kitchen / "frame-000000.depth.png")[1::2, 1::2].astype(np.float64)
    raw[raw == 0] = np.nan
    np.testing.assert_allclose(frame.depth_hw, raw / 1000.0, rtol=1e-6)  # NaN positions must agree


def test_convert_real_frames_to_bag(kitchen: Path, tmp_path: Path) -> None:
    out = tmp_path / "kitchen"
    argv = ["convert", "7scenes", str(kitchen), "--out", str(out), "--frames", "100:106:2"]
    assert main([*argv, "--quiet"]) == 0
    with open_bag(out) as bag:
        assert bag.message_counts() == {
            "/camera/image_raw": 3,
            "/camera/camera_info": 3,
            "/camera/pose": 3,
            "/camera/depth_gt": 3,
        }
        msgs = list(bag.messages(["/camera/camera_info", "/camera/pose", "/camera/depth_gt"]))
    stamps = [1_000_000_000 + round(n * 1e9 / 30) for n in (100, 102, 104)]
    assert sorted({m.log_time_ns for m in msgs}) == stamps
    info = next(m.msg for m in msgs if m.topic == "/camera/camera_info")
    K_33 = camera_info_to_intrinsics(info).K_33
    np.testing.assert_allclose(K_33, COLOUR_K, rtol=1e-12)
    pose_102 = next(m.msg for m in msgs if m.topic == "/camera/pose" and m.log_time_ns == stamps[1])
    expected = load_sevenscenes(kitchen, frames=slice(102, 103))[0].world_T_cam
    np.testing.assert_allclose(pose_to_matrix(pose_102), expected, atol=1e-12)
    in_file = np.loadtxt(kitchen / "frame-000102.pose.txt")
    np.testing.assert_allclose(expected, in_file, atol=1e-3)
    np.testing.assert_array_equal(expected[:3, 3], in_file[:3, 3])
    depths = {m.log_time_ns: m.msg for m in msgs if m.topic == "/camera/depth_gt"}
    depth_104 = image_to_depth(depths[stamps[2]])
    raw = _png(kitchen / "frame-000104.depth.png")
    r, c = np.argwhere((raw > 0) & (raw < 65535))[1234]
    assert depth_104[r, c] == np.float32(raw[r, c] / 1000.0)


def _tiny_scene(root: Path, poses: list[str], intrinsics: str | None = None) -> None:
    root.mkdir()
    for n, pose in enumerate(poses):
        bgr = np.full((6, 8, 3), (10 * n, 100, 200), np.uint8)
        cv2.imwrite(str(root / f"frame-{n:06d}.color.png"), bgr)
        depth = np.full((6, 8), 1500, np.uint16)
        depth[0, 0], depth[0, 1] = 0, 65535
        cv2.imwrite(str(root / f"frame-{n:06d}.depth.png"), depth)
        (root / f"frame-{n:06d}.pose.txt").write_text(pose)
    if intrinsics is not None:
        (root / "camera-intrinsics.txt").write_text(intrinsics)


def test_analytic_folder_invalid_depth_lost_pose_and_default_K(tmp_path: Path) -> None:
    identity = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"
    lost = "-inf -inf -inf -inf\n" * 3 + "0 0 0 1\n"
    _tiny_scene(tmp_path / "s", [identity, lost])
    first, second = load_sevenscenes(tmp_path / "s")
    np.testing.assert_array_equal(first.world_T_cam, np.eye(4))
    assert np.isnan(second.world_T_cam).all()
    np.testing.assert_array_equal(first.K_33, [[585, 0, 320], [0, 585, 240], [0, 0, 1]])
    assert np.isnan(first.depth_hw[0, :2]).all() and first.depth_hw[3, 3] == np.float32(1.5)
    np.testing.assert_array_equal(second.image_hw3[0, 0], [200, 100, 10])  # BGR on disk -> RGB


def test_intrinsics_file_is_used(tmp_path: Path) -> None:
    identity = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"
    _tiny_scene(tmp_path / "s", [identity], intrinsics="500 0 4\n0 501 3\n0 0 1\n")
    (frame,) = load_sevenscenes(tmp_path / "s")
    np.testing.assert_array_equal(frame.K_33, [[500, 0, 4], [0, 501, 3], [0, 0, 1]])


def test_pose_that_is_not_a_rotation_is_refused(tmp_path: Path) -> None:
    _tiny_scene(tmp_path / "s", ["2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"])
    with pytest.raises(DataError, match="frame-000000.pose.txt.*not a rotation"):
        load_sevenscenes(tmp_path / "s")


def test_bad_folders(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        load_sevenscenes(tmp_path / "absent")
    with pytest.raises(DataError, match="no frame-NNNNNN.color.jpg"):
        load_sevenscenes(tmp_path)
    _tiny_scene(tmp_path / "s", ["1 2 3"])
    with pytest.raises(DataError, match="frame-000000.pose.txt.*16 numbers"):
        load_sevenscenes(tmp_path / "s")
