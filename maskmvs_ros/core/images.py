"""Per-image normalisation, and neighbour images as both uint8 and normalised for the warp."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

__all__ = ["MIN_STD", "SourceImages", "image_stats", "normalise_image", "normalise_images"]

MIN_STD = 2.55
"""Smallest per-channel std used to normalise (grey levels; 0.01 of the range), so flat images stay finite."""


def image_stats(images_bhw3: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per image and channel mean and std (grey levels), each float32 (B, 3), on the images' device.

    The std is the unbiased one (N - 1), at least :data:`MIN_STD`. On the CPU the statistics come from
    ``cv2.meanStdDev`` on the uint8 images (integer sums: exact, and about 80x faster than
    ``torch.std_mean`` at 320x240), elsewhere from ``torch.std_mean``.
    """
    B, H, W, _ = images_bhw3.shape
    if images_bhw3.device.type == "cpu":
        stats = [cv2.meanStdDev(np.ascontiguousarray(im)) for im in images_bhw3.numpy()]
        n = H * W
        mean = torch.from_numpy(np.stack([m.ravel() for m, _ in stats]))
        std = torch.from_numpy(np.stack([sd.ravel() for _, sd in stats])) * np.sqrt(n / max(n - 1, 1))
    else:
        std, mean = torch.std_mean(images_bhw3.to(torch.float32), dim=(1, 2))
    return mean.to(torch.float32), std.clamp_min(MIN_STD).to(torch.float32)


def normalise_images(images_bhw3: torch.Tensor, stats: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """uint8 RGB (B, H, W, 3) -> float32 (B, 3, H, W), zero mean and unit std per image and channel.

    ``stats``: the images' :func:`image_stats`, when they are at hand already.
    """
    mean_b3, std_b3 = image_stats(images_bhw3) if stats is None else stats
    x = images_bhw3.permute(0, 3, 1, 2).to(torch.float32, memory_format=torch.contiguous_format)
    return x.sub_(mean_b3[:, :, None, None]).div_(std_b3[:, :, None, None])


def normalise_image(image_hw3: np.ndarray) -> torch.Tensor:
    """uint8 RGB (H, W, 3) -> float32 (3, H, W), zero mean and unit std per channel."""
    return normalise_images(torch.from_numpy(np.ascontiguousarray(image_hw3))[None])[0]


@dataclass(frozen=True, eq=False)
class SourceImages:
    """Neighbour (source) images at network resolution, as the warp reads them.

    The uint8 originals with each image's :func:`image_stats`; the
    normalised float32 images (:func:`normalise_images`) are made on first
    use, so a warp that reads the uint8 ones (``warp_images_to_planes``
    on the CPU) never pays for them. Each neighbour task of the estimator
    has its own instance (:meth:`neighbours`).

    Attributes:
        images_bnhw3: uint8 RGB (B, N, H, W, 3).
        mean_bn3: float32 (B, N, 3) channel means (grey levels).
        std_bn3: float32 (B, N, 3) channel stds (grey levels, at least :data:`MIN_STD`).
    """

    images_bnhw3: torch.Tensor
    mean_bn3: torch.Tensor
    std_bn3: torch.Tensor

    @classmethod
    def from_images(cls, images_bnhw3: torch.Tensor) -> SourceImages:
        """Wrap uint8 RGB (B, N, H, W, 3) images, computing their statistics."""
        B, N, H, W, _ = images_bnhw3.shape
        mean, std = image_stats(images_bnhw3.reshape(B * N, H, W, 3))
        return cls(images_bnhw3, mean.view(B, N, 3), std.view(B, N, 3))

    def __post_init__(self) -> None:
        """Check shapes and dtypes (values are not read: no host sync on a GPU)."""
        im, mean, std = self.images_bnhw3, self.mean_bn3, self.std_bn3
        if im.dim() != 5 or im.shape[-1] != 3 or im.dtype != torch.uint8:
            raise ValueError(f"images_bnhw3: expected uint8 (B, N, H, W, 3), got {im.dtype} {tuple(im.shape)}")
        for name, t in (("mean_bn3", mean), ("std_bn3", std)):
            if tuple(t.shape) != (*im.shape[:2], 3) or t.dtype != torch.float32:
                raise ValueError(f"{name}: expected float32 {(*im.shape[:2], 3)}, got {t.dtype} {tuple(t.shape)}")

    @property
    def normalised_bn3hw(self) -> torch.Tensor:
        """float32 (B, N, 3, H, W): zero mean and unit std per image and channel (made once, on first use)."""
        cached = self.__dict__.get("_normalised_bn3hw")
        if cached is None:
            B, N, H, W, _ = self.images_bnhw3.shape
            stats = (self.mean_bn3.reshape(B * N, 3), self.std_bn3.reshape(B * N, 3))
            cached = normalise_images(self.images_bnhw3.reshape(B * N, H, W, 3), stats).view(B, N, 3, H, W)
            object.__setattr__(self, "_normalised_bn3hw", cached)  # frozen: set once, lock-free
        return cached

    def neighbours(self, sl: slice) -> SourceImages:
        """The neighbours ``sl`` of every batch element (dimension N sliced)."""
        return SourceImages(self.images_bnhw3[:, sl], self.mean_bn3[:, sl], self.std_bn3[:, sl])
