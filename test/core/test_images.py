"""Per-image normalisation and the warp's source images (core/images.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from maskmvs_ros.core.images import MIN_STD, SourceImages, image_stats, normalise_image, normalise_images


def test_normalise_image() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    x = normalise_image(img)
    assert x.shape == (3, 20, 30) and x.dtype == torch.float32
    torch.testing.assert_close(x.mean(dim=(1, 2)), torch.zeros(3), atol=1e-5, rtol=0)
    torch.testing.assert_close(x.std(dim=(1, 2)), torch.ones(3), atol=1e-5, rtol=0)
    # A per-image gain and offset does not change the normalised image.
    half = img // 2
    for changed in (half + 40, half * 2):
        same = normalise_image(changed.astype(np.uint8))
        torch.testing.assert_close(same, normalise_image(half), atol=1e-5, rtol=0)


def test_flat_image_does_not_divide_by_zero() -> None:
    assert torch.all(normalise_image(np.full((8, 8, 3), 77, np.uint8)) == 0)


def test_image_stats_are_the_unbiased_ones_clamped() -> None:
    rng = np.random.default_rng(1)
    images = rng.integers(0, 256, (2, 24, 32, 3), dtype=np.uint8)
    images[1, ..., 2] = 9  # a flat channel
    mean, std = image_stats(torch.from_numpy(images))
    assert mean.dtype == std.dtype == torch.float32 and mean.shape == std.shape == (2, 3)
    np.testing.assert_allclose(mean.numpy(), images.mean(axis=(1, 2)), rtol=1e-6)
    want = np.maximum(images.std(axis=(1, 2), ddof=1), MIN_STD)
    np.testing.assert_allclose(std.numpy(), want, rtol=1e-6)
    assert std[1, 2] == np.float32(MIN_STD)


def test_source_images_normalise_lazily_and_slice_by_neighbour() -> None:
    rng = np.random.default_rng(2)
    u8 = torch.from_numpy(rng.integers(0, 256, (1, 3, 16, 20, 3), dtype=np.uint8))
    src = SourceImages.from_images(u8)
    assert "_normalised_bn3hw" not in src.__dict__  # made on first use only
    x = src.normalised_bn3hw
    assert x.shape == (1, 3, 3, 16, 20) and src.normalised_bn3hw is x
    for n in range(3):
        assert torch.equal(x[0, n], normalise_images(u8[0, n : n + 1])[0])
    last = src.neighbours(slice(1, 3))
    assert last.images_bnhw3.shape[1] == 2 and torch.equal(last.normalised_bn3hw, x[:, 1:3])


def test_source_images_reject_wrong_shapes_and_dtypes() -> None:
    u8 = torch.zeros(1, 2, 8, 10, 3, dtype=torch.uint8)
    stats = torch.ones(1, 2, 3)
    for images, mean, std, field in (
        (u8.float(), stats, stats, "images_bnhw3"),
        (u8[0], stats, stats, "images_bnhw3"),
        (u8, stats[:, :1], stats, "mean_bn3"),
        (u8, stats, stats.double(), "std_bn3"),
    ):
        with pytest.raises(ValueError, match=field):
            SourceImages(images, mean, std)
