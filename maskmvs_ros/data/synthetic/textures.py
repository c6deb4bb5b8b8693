"""Procedural, tileable RGB textures for the synthetic scenes.

Every texture is a square, periodic ``(S, S, 3)`` float32 albedo tile in
[0, 1]. Periodicity comes for free from building patterns in the Fourier
domain or from integer frequencies, so a surface can wrap its metric UV
coordinates (``uv_m * density_px_per_m``) around the tile without seams.

The tiles are band-limited (the finest detail spans a few texels) so that,
sampled bilinearly at roughly one texel per image pixel, a surface point has
the same colour from every view (no aliasing shimmer), which multi-view
matching relies on.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

__all__ = [
    "TextureKind",
    "TEXTURED_KINDS",
    "make_texture",
    "fft_noise",
    "gradient_energy",
]


class TextureKind(str, Enum):
    """Families of procedural textures."""

    NOISE = "noise"  # multi-octave 1/f noise
    STRIPES = "stripes"  # oriented sinusoidal stripes with noise warp
    CHECKER = "checker"  # checkerboard, softened
    BLOBS = "blobs"  # thresholded low-frequency noise
    GRADIENT = "gradient"  # one smooth periodic ramp plus mid-scale noise
    LOW = "low"  # near-uniform colour: the "low-texture" case


#: The kinds that carry visible texture (everything except ``LOW``).
TEXTURED_KINDS: tuple[TextureKind, ...] = tuple(k for k in TextureKind if k is not TextureKind.LOW)


def _freq_radius(size: int) -> np.ndarray:
    """Radial frequency (cycles per tile) of an ``rfft2`` grid, shape (S, S//2+1)."""
    fy = np.fft.fftfreq(size) * size
    fx = np.fft.rfftfreq(size) * size
    return np.sqrt(fy[:, None] ** 2 + fx[None, :] ** 2)


def fft_noise(
    rng: np.random.Generator,
    size: int,
    beta: float = 1.0,
    f_min: float = 1.0,
    f_max: float | None = None,
) -> np.ndarray:
    """Periodic band-limited noise with power spectrum ~ 1 / f^(2 beta).

    Args:
        rng: random source.
        size: tile side S in texels.
        beta: spectral slope (1 = pink-ish, larger = smoother).
        f_min: low end of the pass band, cycles per tile.
        f_max: high end of the pass band, cycles per tile (default S/6, so the finest detail is about 6 texels).

    Returns:
        float32 (S, S), zero mean, unit standard deviation.
    """
    f_max = size / 6.0 if f_max is None else f_max
    radius = _freq_radius(size)
    amp = np.where((radius >= f_min) & (radius <= f_max), 1.0 / np.maximum(radius, 1.0) ** beta, 0.0)
    spec = (rng.standard_normal(radius.shape) + 1j * rng.standard_normal(radius.shape)) * amp
    out = np.fft.irfft2(spec, s=(size, size))
    std = out.std()
    return ((out - out.mean()) / (std if std > 0 else 1.0)).astype(np.float32)


def _fft_blur(tile: np.ndarray, sigma_texels: float) -> np.ndarray:
    """Periodic Gaussian blur of a (S, S) tile (wraps at the borders)."""
    size = tile.shape[0]
    radius = _freq_radius(size) / size  # cycles per texel
    gain = np.exp(-2.0 * (np.pi * sigma_texels * radius) ** 2)
    return np.fft.irfft2(np.fft.rfft2(tile) * gain, s=tile.shape).astype(np.float32)


def _unit(x: np.ndarray) -> np.ndarray:
    """Rescale to [0, 1]."""
    lo, hi = float(x.min()), float(x.max())
    return ((x - lo) / (hi - lo if hi > lo else 1.0)).astype(np.float32)


def _pattern(kind: TextureKind, rng: np.random.Generator, size: int) -> np.ndarray:
    """Single-channel periodic pattern in [0, 1] for one texture family."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size  # tile coords in [0, 1)
    if kind is TextureKind.NOISE:
        return _unit(fft_noise(rng, size, beta=rng.uniform(0.6, 1.4), f_min=1.0))
    if kind is TextureKind.STRIPES:
        k1, k2 = int(rng.integers(2, 12)), int(rng.integers(-6, 7))
        warp = 0.6 * fft_noise(rng, size, beta=2.0, f_max=4.0)
        phase = 2.0 * np.pi * (k1 * xx + k2 * yy) + warp
        return _unit(_fft_blur(0.5 + 0.5 * np.tanh(2.5 * np.sin(phase)), 1.0))
    if kind is TextureKind.CHECKER:
        n = int(rng.choice([4, 6, 8, 10, 12, 16]))
        board = ((np.floor(xx * n + 0.5) + np.floor(yy * n + 0.5)) % 2).astype(np.float32)  # seam mid-square
        return _unit(_fft_blur(board, 1.2))
    if kind is TextureKind.BLOBS:
        field = fft_noise(rng, size, beta=2.0, f_min=1.0, f_max=size / 12.0)
        return _unit(0.5 + 0.5 * np.tanh(3.0 * field))
    if kind is TextureKind.GRADIENT:
        kx, ky = int(rng.integers(0, 2)), int(rng.integers(0, 2))
        kx = 1 if kx == 0 and ky == 0 else kx
        ramp = 0.5 + 0.5 * np.cos(2.0 * np.pi * (kx * xx + ky * yy) + rng.uniform(0, 2 * np.pi))
        return _unit(ramp + 0.25 * fft_noise(rng, size, beta=1.5, f_min=2.0, f_max=size / 10.0))
    raise ValueError(f"no pattern for texture kind {kind!r}")


def make_texture(kind: TextureKind, rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Build one periodic RGB albedo tile.

    Textured kinds mix two random colours by the pattern and add a colour-noise
    layer at several scales, so there is detail from a few texels up to the
    whole tile. ``LOW`` is a single colour with a faint, very smooth variation
    (peak-to-peak under 1 % of full scale): practically no matchable texture.

    Args:
        kind: texture family.
        rng: random source (the tile is a pure function of its state).
        size: tile side S in texels.

    Returns:
        float32 (S, S, 3) albedo in [0, 1].
    """
    kind = TextureKind(kind)
    if kind is TextureKind.LOW:
        base = rng.uniform(0.25, 0.8, size=3).astype(np.float32)
        faint = 0.003 * fft_noise(rng, size, beta=2.0, f_min=1.0, f_max=2.0)
        return np.clip(base[None, None, :] + faint[:, :, None], 0.0, 1.0).astype(np.float32)
    pattern = _pattern(kind, rng, size)
    c1 = rng.uniform(0.05, 0.95, size=3).astype(np.float32)
    c2 = rng.uniform(0.05, 0.95, size=3).astype(np.float32)
    if np.abs(c1 - c2).max() < 0.3:  # keep the pattern visible
        c2 = np.where(c1 > 0.5, c1 - 0.45, c1 + 0.45).astype(np.float32)
    tile = c1 * (1.0 - pattern[:, :, None]) + c2 * pattern[:, :, None]
    detail = 0.06 * fft_noise(rng, size, beta=0.8, f_min=4.0)
    tint = 0.03 * np.stack([fft_noise(rng, size, beta=1.2, f_max=size / 8.0) for _ in range(3)], axis=-1)
    return np.clip(tile + detail[:, :, None] + tint, 0.0, 1.0).astype(np.float32)


def gradient_energy(gray_hw: np.ndarray, mask_hw: np.ndarray | None = None) -> float:
    """Mean squared central-difference gradient of a grey image (units: value^2 / px^2).

    A simple measure of local texture: a matcher has nothing to lock onto where
    this is near the noise floor. Only pixels whose 4-neighbours all lie in
    ``mask_hw`` (when given) are counted.
    """
    g = np.asarray(gray_hw, dtype=np.float64)
    gx = 0.5 * (g[1:-1, 2:] - g[1:-1, :-2])
    gy = 0.5 * (g[2:, 1:-1] - g[:-2, 1:-1])
    energy = gx**2 + gy**2
    if mask_hw is None:
        return float(energy.mean())
    m = np.asarray(mask_hw, dtype=bool)
    inner = m[1:-1, 1:-1] & m[1:-1, 2:] & m[1:-1, :-2] & m[2:, 1:-1] & m[:-2, 1:-1]
    if not inner.any():
        return float("nan")
    return float(energy[inner].mean())
