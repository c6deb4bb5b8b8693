"""Generic posed RGB-D folder reader and converter, on folders built in tmp_path."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from maskmvs_ros.bag import open_bag
from maskmvs_ros.cli.main import main
from maskmvs_ros.data.datasets import PoseFormat, load_generic
from maskmvs_ros.errors import DataError
from maskmvs_ros.msgs.camera_info import camera_info_to_intrinsics
from maskmvs_ros.msgs.image import image_to_depth, image_to_rgb
from maskmvs_ros.msgs.pose import pose_to_matrix

NAMES = ["f10", "f0", "f2", "f1"]  # natural order: f0 f1 f2 f10
ORDER = [0, 1, 2, 10]


def _pose(i: int) -> np.ndarray:
    c, s = np.cos(0.2 * i), np.sin(0.2 * i)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    T[:3, 3] = [0.1 * i, 0.0, -0.3 * i]
    return T


def _folder(root: Path, images: str = "rgb", depth: str | None = "depth", ext: str = ".png") -> Path:
    (root / images).mkdir(parents=True)
    if depth:
        (root / depth).mkdir()
    for name in NAMES:
        n = int(name[1:])
        bgr = np.full((6, 8, 3), (0, 0, 10 * n), np.uint8)
        cv2.imwrite(str(root / images / f"{name}{ext}"), bgr)
        if depth:
            raw = np.full((6, 8), 100 * (n + 1), np.uint16)
            raw[0, 0] = 0
            cv2.imwrite(str(root / depth / f"{name}.png"), raw)
    (root / images / "notes.txt").write_text("not an image")  # the glob must skip it
    return root


def _line(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def _write_4x4_rows(path: Path) -> None:
    path.write_text("".join("\n".join(_line(row) for row in _pose(i)) + "\n" for i in ORDER))


def test_folder_with_4x4_poses_natural_order_and_K_file(tmp_path: Path) -> None:
    root = _folder(tmp_path / "g")
    _write_4x4_rows(root / "poses.txt")
    (root / "K.txt").write_text("50 0 3.5\n0 51 2.5\n0 0 1\n")
    frames = list(load_generic(root))
    assert [int(f.image_hw3[0, 0, 0]) for f in frames] == [10 * n for n in ORDER]  # red = RGB[0]
    assert [f.stamp_ns for f in frames] == [1_000_000_000 + round(i * 1e9 / 30) for i in range(4)]
    for n, frame in zip(ORDER, frames):
        np.testing.assert_allclose(frame.world_T_cam, _pose(n), atol=1e-15)
        np.testing.assert_array_equal(frame.K_33, [[50, 0, 3.5], [0, 51, 2.5], [0, 0, 1]])
        assert np.isnan(frame.depth_hw[0, 0]) and frame.depth_hw[1, 1] == np.float32(0.1 * (n + 1))
    (small,) = load_generic(root, frames=slice(3, None), size=(3, 4))
    assert small.image_hw3.shape == (3, 4, 3) and small.depth_hw.shape == (3, 4)
    np.testing.assert_allclose(small.K_33, [[25, 0, 1.5], [0, 25.5, 1.0], [0, 0, 1]])


@pytest.mark.parametrize("fmt", ["kitti", "flat16", "per_frame", "tum"])
def test_pose_formats(tmp_path: Path, fmt: str) -> None:
    root = _folder(tmp_path / "g", depth=None)
    poses = "poses.txt"
    if fmt == "kitti":
        (root / poses).write_text("".join(_line(_pose(i)[:3].ravel()) + "\n" for i in ORDER))
    elif fmt == "flat16":
        rows = "".join(_line(_pose(i).ravel()) + "\n" for i in ORDER)
        (root / poses).write_text("# comment\n" + rows)
    elif fmt == "per_frame":
        (root / "poses").mkdir()
        for i in ORDER:
            np.savetxt(root / "poses" / f"p{i}.txt", _pose(i))
        poses = "poses/*.txt"
    else:
        lines = []
        for k, i in enumerate(ORDER):
            angle = 0.2 * i  # rotation about y
            quaternion = (0, np.sin(angle / 2), 0, np.cos(angle / 2))
            lines.append(f"{5 + k * 0.5:.1f} " + _line([0.1 * i, 0, -0.3 * i, *quaternion]))
        (root / poses).write_text("\n".join(lines) + "\n")
    sequence = load_generic(root, poses=poses, K_33=np.eye(3) * [10, 10, 1])
    assert len(sequence) == 4
    for i, frame in zip(ORDER, sequence):
        np.testing.assert_allclose(frame.world_T_cam, _pose(i), atol=1e-12)
        assert frame.depth_hw is None
    if fmt == "tum":
        assert [f.stamp_ns for f in sequence] == [k * 500_000_000 for k in (10, 11, 12, 13)]


def test_mismatches_and_missing_parts_are_data_errors(tmp_path: Path) -> None:
    root = _folder(tmp_path / "g")
    with pytest.raises(DataError, match="poses 'poses.txt' matches no file"):
        load_generic(root)
    (root / "poses.txt").write_text("1 0 0 0\n" * 3)
    with pytest.raises(DataError, match="not valid 4x4 poses"):
        load_generic(root)
    (root / "poses.txt").write_text("1 2 3\n")
    with pytest.raises(DataError, match=r"cannot infer the format.*\[3\]"):
        load_generic(root)
    _write_4x4_rows(root / "poses.txt")
    with pytest.raises(DataError, match="K.txt.*--intrinsics"):
        load_generic(root)
    with pytest.raises(DataError, match="image glob 'nothing/\\*' matches no images"):
        load_generic(root, images="nothing/*", K_33=np.eye(3))
    (root / "depth" / "f10.png").unlink()
    expected = "depth glob 'depth/\\*' matches 3 files but image glob 'rgb/\\*' matches 4"
    with pytest.raises(DataError, match=expected):
        load_generic(root, K_33=np.eye(3))
    with pytest.raises(DataError, match="hold 4 poses but image glob 'rgb/f1\\*' matches 2 images"):
        load_generic(root, images="rgb/f1*", depths=None, K_33=np.eye(3))


def test_convert_generic_folder_with_options(tmp_path: Path) -> None:
    root = _folder(tmp_path / "g", images="color", depth="d", ext=".jpg")
    (root / "traj.txt").write_text("".join(f"{7 + k} 0 0 {k} 0 0 0 1\n" for k in range(4)))
    out = tmp_path / "bag"
    argv = ["convert", "generic", str(root), "--out", str(out)]
    argv += ["--images", "color/*.jpg", "--depths", "d/*"]
    argv += ["--poses", "traj.txt", "--pose-format", PoseFormat.TUM.value, "--depth-scale", "5000"]
    argv += ["--intrinsics", "50,51,3.5,2.5", "--frames", "1:", "--quiet"]
    assert main(argv) == 0
    with open_bag(out) as bag:
        assert set(bag.message_counts().values()) == {3}
        msgs = list(bag.messages())
    assert sorted({m.log_time_ns for m in msgs}) == [8 * 10**9, 9 * 10**9, 10 * 10**9]
    by = {(m.topic, m.log_time_ns): m.msg for m in msgs}
    K_33 = camera_info_to_intrinsics(by["/camera/camera_info", 9 * 10**9]).K_33
    np.testing.assert_array_equal(K_33, [[50, 0, 3.5], [0, 51, 2.5], [0, 0, 1]])
    np.testing.assert_allclose(pose_to_matrix(by["/camera/pose", 9 * 10**9])[:3, 3], [0, 0, 2])
    depth = image_to_depth(by["/camera/depth_gt", 10 * 10**9])  # frame f10: raw 1100
    assert np.isnan(depth[0, 0]) and depth[2, 2] == np.float32(1100 / 5000)
    assert abs(int(image_to_rgb(by["/camera/image_raw", 10 * 10**9])[3, 3, 0]) - 100) <= 2  # jpeg
