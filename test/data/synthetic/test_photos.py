"""Photographs as periodic texture tiles (maskmvs_ros.data.synthetic.photos) and their use in sequences."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from maskmvs_ros.data.synthetic.photos import list_photos, photo_tile
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, generate_sequence, sequence_setup
from maskmvs_ros.errors import DataError

SMALL = SyntheticConfig(width=64, height=48, frames=3, seed=7, texture_size=64)


@pytest.fixture
def photo_dir(tmp_path: Path) -> Path:
    """Three 'photographs': smooth random colour fields with edges, as JPEG and PNG files."""
    rng = np.random.default_rng(0)
    folder = tmp_path / "photos"
    (folder / "sub").mkdir(parents=True)
    for k, name in enumerate(("a.jpg", "b.png", "sub/c.JPG")):
        img = cv2.resize(rng.integers(0, 256, (12, 16, 3), dtype=np.uint8), (160, 120), interpolation=cv2.INTER_CUBIC)
        img[40 + 10 * k :, 30:] //= 2
        cv2.imwrite(str(folder / name), img)
    (folder / "notes.txt").write_text("not a photograph")
    return folder


def test_list_photos_searches_folders_recursively(photo_dir: Path) -> None:
    assert [p.name for p in list_photos([photo_dir])] == ["a.jpg", "b.png", "c.JPG"]
    assert list_photos([photo_dir / "b.png"]) == (photo_dir / "b.png",)


def test_list_photos_errors_name_the_source(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="absent.*neither"):
        list_photos([tmp_path / "absent"])
    with pytest.raises(DataError, match="no .jpg"):
        list_photos([tmp_path])


def test_photo_tile_is_periodic_deterministic_and_from_the_photo(photo_dir: Path) -> None:
    path = photo_dir / "b.png"
    tile = photo_tile(path, np.random.default_rng(3), 64)
    assert tile.shape == (64, 64, 3) and tile.dtype == np.float32
    assert 0.0 <= tile.min() and tile.max() <= 1.0 and tile.std() > 0.02
    # mirrored 2 x 2 block: the last row/column continue into the first without a seam
    np.testing.assert_array_equal(tile[:, 0], tile[:, -1])
    np.testing.assert_array_equal(tile[0], tile[-1])
    np.testing.assert_array_equal(tile, photo_tile(path, np.random.default_rng(3), 64))
    assert not np.array_equal(tile, photo_tile(path, np.random.default_rng(4), 64))
    colours = cv2.imread(str(path))[..., ::-1].reshape(-1, 3).mean(0) / 255.0
    assert np.abs(tile.reshape(-1, 3).mean(0) - colours).max() < 0.15


def test_photo_tile_refuses_too_small_photos(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "tiny.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(DataError, match="tiny.png"):
        photo_tile(tmp_path / "tiny.png", np.random.default_rng(0), 64)


def test_photo_textures_reach_the_scene_and_the_images(photo_dir: Path) -> None:
    plain = dataclasses.replace(SMALL)
    photo = dataclasses.replace(SMALL, texture_photos=(str(photo_dir),), photo_fraction=1.0)
    scene_plain, _, _ = sequence_setup(plain)
    scene_photo, _, _ = sequence_setup(photo)
    assert len(scene_photo.textures) == len(scene_plain.textures) + 8
    n_proc = len(scene_plain.textures) - 1
    textured = [m for m in scene_photo.materials if not m.low_texture]
    assert textured and all(n_proc <= m.texture < n_proc + 8 for m in textured)
    a, b = next(generate_sequence(plain)), next(generate_sequence(photo))
    assert not np.array_equal(a.image_hw3, b.image_hw3)
    assert np.isfinite(b.depth_hw).all()


def test_photo_fraction_zero_keeps_the_procedural_sequence_bit_for_bit(photo_dir: Path) -> None:
    off = dataclasses.replace(SMALL, texture_photos=(str(photo_dir),), photo_fraction=0.0)
    for a, b in zip(generate_sequence(SMALL), generate_sequence(off)):
        np.testing.assert_array_equal(a.image_hw3, b.image_hw3)


def test_scene_scale_scales_depth_and_positions_not_images() -> None:
    near = dataclasses.replace(SMALL, scene_scale=0.25)
    for a, b in zip(generate_sequence(SMALL), generate_sequence(near)):
        np.testing.assert_array_equal(a.image_hw3, b.image_hw3)
        np.testing.assert_allclose(b.depth_hw, 0.25 * a.depth_hw, rtol=1e-6)
        np.testing.assert_allclose(b.world_T_cam[:3, 3], 0.25 * a.world_T_cam[:3, 3])
        np.testing.assert_array_equal(b.world_T_cam[:3, :3], a.world_T_cam[:3, :3])


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"photo_fraction": 0.5}, "texture_photos"),
        ({"photo_fraction": 1.5}, "photo_fraction"),
        ({"scene_scale": 0.0}, "scene_scale"),
    ],
)
def test_bad_photo_and_scale_settings_name_the_field(changes: dict, field: str) -> None:
    with pytest.raises(DataError, match=field):
        dataclasses.replace(SMALL, **changes).validate()
