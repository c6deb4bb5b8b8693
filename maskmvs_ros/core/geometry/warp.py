"""Planar homographies and one-call batched warping onto fronto-parallel planes.

For a fronto-parallel plane ``z = d`` (metres) in the reference camera, a
reference pixel ``p`` maps to the neighbour (source) pixel

    H_i p,   H_i = K_src (R + t (0, 0, 1/d_i)) K^-1      (paper, Sec. 3.2)

with ``(R, t)`` = ``src_T_ref`` and ``K_src = K`` unless the source has its
own intrinsics. Because the last row of a pinhole ``K^-1`` is (0, 0, 1),
this is ``H_i p = A p + b / d_i`` with ``A = K_src R K^-1`` and
``b = K_src t``: the warp computes ``A p`` once per pixel and adds ``b / d_i``
per plane, in float32, on a cached pixel grid. Pixel coordinates are in
pixels with the centre of the top-left pixel at (0, 0).

On the CPU, outside autograd, each plane's warp is one
``cv2.warpPerspective`` call instead (:func:`_warp_planes_cv2`): OpenCV
computes the sample positions row by row in its own SIMD loop, about 5x
faster than the tensor arithmetic at 320x240, with the same samples. The
estimator's warp, :func:`warp_images_to_planes`, reads the neighbours'
uint8 images there for a 16-bit network input: OpenCV warps them in
uint8 and a table per view and channel normalises each plane into the
network's dtype (:func:`_warp_planes_cv2_u8`, a quarter less time than
warping the normalised float32 images at 320x240).
"""

from __future__ import annotations

import functools
import threading

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from maskmvs_ros.core.images import SourceImages

__all__ = ["plane_homographies", "plane_sweep_affine", "rgbw_buffer", "warp_images_to_planes", "warp_to_planes"]

_MIN_Z = 1e-6
"""Smallest projective depth (source camera z per reference z) counted as in front of the source."""
_EDGE_TOL_PX = 1e-4
"""How far (px) outside the source's outermost pixel centres a sample still counts as valid (float rounding)."""


def _pinhole_inverse(K_b33: torch.Tensor) -> torch.Tensor:
    """Closed-form inverse of pinhole intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` (no host sync)."""
    fx, s, cx = K_b33[..., 0, 0], K_b33[..., 0, 1], K_b33[..., 0, 2]
    fy, cy = K_b33[..., 1, 1], K_b33[..., 1, 2]
    inv = torch.zeros_like(K_b33)
    inv[..., 0, 0] = 1.0 / fx
    inv[..., 0, 1] = -s / (fx * fy)
    inv[..., 0, 2] = (s * cy - cx * fy) / (fx * fy)
    inv[..., 1, 1] = 1.0 / fy
    inv[..., 1, 2] = -cy / fy
    inv[..., 2, 2] = 1.0
    return inv


def plane_sweep_affine(
    K_b33: torch.Tensor, src_T_ref_bn44: torch.Tensor, K_src_bn33: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """``A = K_src R K^-1`` (B, N, 3, 3) and ``b = K_src t`` (B, N, 3): ``H_i p = A p + b / d_i``.

    Args:
        K_b33: (B, 3, 3) reference pinhole intrinsics (px).
        src_T_ref_bn44: (B, N, 4, 4) reference-to-source poses (m).
        K_src_bn33: optional (B, N, 3, 3) source intrinsics; default ``K_b33``.
    """
    K_src = K_b33[:, None] if K_src_bn33 is None else K_src_bn33.to(K_b33)
    R = src_T_ref_bn44[..., :3, :3].to(K_b33)
    t = src_T_ref_bn44[..., :3, 3:4].to(K_b33)
    A = K_src @ R @ _pinhole_inverse(K_b33)[:, None]
    return A, (K_src @ t)[..., 0]


def plane_homographies(
    K_b33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    depths_d: torch.Tensor,
    K_src_bn33: torch.Tensor | None = None,
) -> torch.Tensor:
    """Homographies (B, N, D, 3, 3) from reference pixels to source pixels for every plane.

    Args:
        K_b33: (B, 3, 3) reference intrinsics (px).
        src_T_ref_bn44: (B, N, 4, 4) reference-to-source poses (m).
        depths_d: (D,) plane depths in metres (reference camera z).
        K_src_bn33: optional (B, N, 3, 3) source intrinsics; default ``K_b33``.
    """
    A, b = plane_sweep_affine(K_b33, src_T_ref_bn44, K_src_bn33)
    inv_d = (1.0 / depths_d).to(K_b33)
    # b n^T K^-1 = b (0, 0, 1) because the last row of K^-1 is (0, 0, 1).
    bn = torch.zeros(*b.shape, 3, dtype=b.dtype, device=b.device)
    bn[..., 2] = b
    return A.unsqueeze(2) + bn.unsqueeze(2) * inv_d.view(1, 1, -1, 1, 1)


@functools.lru_cache(maxsize=8)
def _grid_constants(
    height: int, width: int, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor, tuple[float, float]]:
    """Per image size, made once (so the loop copies nothing from the host).

    - pixel centre coordinates ``x`` and ``y`` (2, H*W) float32, row-major;
    - the float64 (3, 3) map from pixels to ``grid_sample`` coordinates
      (align_corners=False: -1 is the left edge of pixel 0, ``g = (2 u + 1) / size - 1``);
    - (x, y) limits of ``|g|`` for a valid sample: the outermost pixel centres, plus :data:`_EDGE_TOL_PX`.
    """
    ys, xs = torch.meshgrid(
        torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32), indexing="ij"
    )
    pix_2p = torch.stack([xs.reshape(-1), ys.reshape(-1)])
    to_grid_33 = torch.tensor(
        [[2.0 / width, 0.0, 1.0 / width - 1.0], [0.0, 2.0 / height, 1.0 / height - 1.0], [0.0, 0.0, 1.0]],
        dtype=torch.float64,
    )
    lim_x, lim_y = (1.0 - (1.0 - 2 * _EDGE_TOL_PX) / size for size in (width, height))
    return pix_2p.to(device), to_grid_33.to(device), (lim_x, lim_y)


_WORKSPACE = threading.local()


def _workspace(bn: int, d: int, p: int, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, ...]:
    """Scratch tensors of one warp size, kept per thread: ``z``, ``gx``, ``gy``, ``|g|``, a bool and the grid.

    Fresh tensors of a few MB cost page faults on every call; these are reused (each thread warps on its own,
    and keeps the tensors of its last size: about 30 MB for one neighbour at 320x240).
    """
    key = (bn, d, p, dtype, device, torch.is_inference_mode_enabled())
    cached = getattr(_WORKSPACE, "tensors", None)
    if cached is None or cached[0] != key:
        floats = [torch.empty(bn, d, p, dtype=torch.float32, device=device) for _ in range(4)]
        flags = torch.empty(bn, d, p, dtype=torch.bool, device=device)
        grid = torch.empty(bn, d, p, 2, dtype=dtype, device=device)
        cached = (key, (*floats, flags, grid))
        _WORKSPACE.tensors = cached
    return cached[1]


_CV2_FLAGS = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP

_MIN_UINT8_STD = 8.0
"""Smallest channel std (grey levels) for the uint8 warp: below it a grey level is more than 1/8 of the
normalised unit, and :func:`warp_images_to_planes` warps the normalised float32 images instead."""


def _cv2_homographies(
    K_b33: torch.Tensor, src_T_ref_bn44: torch.Tensor, depths_d: torch.Tensor, K_src_bn33: torch.Tensor | None
) -> np.ndarray:
    """(B, N, D, 3, 3) float64 homographies for OpenCV (a few 3x3 per view)."""
    return plane_homographies(
        K_b33.to(torch.float64),
        src_T_ref_bn44.to(torch.float64),
        depths_d.to(torch.float64),
        None if K_src_bn33 is None else K_src_bn33.to(torch.float64),
    ).numpy()


def _in_front(H_bnd33: np.ndarray, height: int, width: int) -> bool:
    """Whether every plane point seen by an (H, W) reference is in front of its source camera.

    The projective depth is affine in the pixel, so it is positive on the whole image when it is at the
    four corner pixels.
    """
    corners_34 = np.array(
        [[0.0, width - 1.0, 0.0, width - 1.0], [0.0, 0.0, height - 1.0, height - 1.0], [1.0, 1.0, 1.0, 1.0]]
    )
    return bool((H_bnd33[..., 2, :] @ corners_34).min() > _MIN_Z)


def _scratch_planes(n: int, height: int, width: int) -> torch.Tensor:
    """A per-thread float32 (n, H, W, 4) buffer that OpenCV warps into before the cast (reused: never returned)."""
    cached = getattr(_WORKSPACE, "planes", None)
    if cached is None or cached.shape != (n, height, width, 4):
        cached = torch.empty(n, height, width, 4)
        _WORKSPACE.planes = cached
    return cached


_CHUNK_BYTES = 1 << 20
"""Float32 warps cast to a 16-bit dtype a few planes at a time, about this many bytes, while they are in cache."""

_OUTSIDE = 1.0 - 1.0 / _EDGE_TOL_PX
"""The fourth channel's border value: a sample is ``1 - (share of its footprint outside) / tol``, so it is
positive exactly where less than :data:`_EDGE_TOL_PX` of it lies outside the source (fits float16)."""


def _warp_planes_cv2(
    src_bnchw: torch.Tensor, H_bnd33: np.ndarray, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """:func:`warp_to_planes` on the CPU, one ``cv2.warpPerspective`` per (view, plane); None where it can't.

    Each source gets a fourth channel of ones with :data:`_OUTSIDE` beyond
    its border, and every plane's warp is written into one
    ``(B, N, D, H, W, 4)`` buffer of ``dtype``: RGB, then the fourth
    channel, 1 where all four taps are in the source and positive exactly
    where less than :data:`_EDGE_TOL_PX` of the sample's footprint is
    outside (the grid path's valid samples: within the tolerance of the
    outermost pixel centres). The warped tensor returned is a
    (B, N, D, 3, H, W) view of the buffer (:func:`rgbw_buffer` gets it back). For a 16-bit
    ``dtype`` OpenCV warps a few planes at a time into float32 scratch,
    each chunk is cast while it is still in cache (the float32 planes never
    travel to memory and back), and the valid mask is the sign of each
    pixel's four 16-bit channels read as one 64-bit word: the fourth channel
    holds the word's sign bit, so one comparison per pixel takes it.

    A plane point behind the source camera would project through it, so
    this returns None (and the grid path runs) unless the projective depth
    is positive at all four corner pixels: it is affine in the pixel, so it
    is then positive on the whole image.

    Args:
        src_bnchw: (B, N, 3, H, W) float32 CPU source images.
        H_bnd33: (B, N, D, 3, 3) float64 homographies, reference px -> source px.
        dtype: float32, or a 16-bit float dtype for the warped samples.
    """
    B, N, C, H, W = src_bnchw.shape
    D = H_bnd33.shape[2]
    if C != 3 or not _in_front(H_bnd33, H, W):
        return None
    M_vd33 = H_bnd33.reshape(B * N, D, 3, 3)
    src_vchw = src_bnchw.reshape(B * N, C, H, W).numpy()
    ones_hw = np.ones((H, W), dtype=np.float32)
    out = torch.empty(B * N, D, H, W, 4, dtype=dtype)
    valid = torch.empty(B * N, D, H, W, dtype=torch.bool)
    direct = dtype == torch.float32  # OpenCV warps into ``out`` itself; else into float32 scratch, then cast
    chunk = D if direct else max(1, min(D, _CHUNK_BYTES // (H * W * 16)))
    scratch = out if direct else _scratch_planes(chunk, H, W)
    # 16-bit: a pixel's four channels as one float64 whose sign is the fourth channel's (never NaN: finite halves).
    words_vdhw = None if direct else out.view(torch.int64).numpy().view(np.float64)
    valid_np = valid.numpy().view(np.uint8)
    fourth_hw = np.empty((H, W), dtype=np.float32)
    border = (0.0, 0.0, 0.0, _OUTSIDE)
    target_np = scratch.numpy()  # what OpenCV warps into
    plane = H * W * 4
    out_flat = out.view(-1)
    for v in range(B * N):
        src_hw4 = cv2.merge([*src_vchw[v], ones_hw])  # RGB1 interleaved, in one SIMD pass
        for d0 in range(0, D, chunk):
            n = min(chunk, D - d0)
            planes_np = target_np[v] if direct else target_np[:n]  # direct: one chunk of all D planes
            for k in range(n):
                cv2.warpPerspective(
                    src_hw4,
                    M_vd33[v, d0 + k],
                    (W, H),
                    dst=planes_np[k],
                    flags=_CV2_FLAGS,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=border,
                )
            if not direct:  # flat: about 20% faster than torch's copy of the (n, H, W, 4) views
                out_flat[(v * D + d0) * plane : (v * D + d0 + n) * plane].copy_(scratch.view(-1)[: n * plane])
            for k in range(n):  # OpenCV's SIMD passes: about 5x faster than a strided torch.gt
                # 255 where inside, made 1 below (OpenCV's stubs omit the scalar second operand)
                if words_vdhw is None:  # direct
                    cv2.extractChannel(planes_np[k], 3, dst=fourth_hw)
                    cv2.compare(fourth_hw, 0.0, cv2.CMP_GT, dst=valid_np[v, d0 + k])  # type: ignore[call-overload]
                else:
                    cv2.compare(words_vdhw[v, d0 + k], 0.0, cv2.CMP_GT, dst=valid_np[v, d0 + k])  # type: ignore[call-overload]
    np.bitwise_and(valid_np, 1, out=valid_np)
    return _rgb_view(out.view(B, N, D, H, W, 4)), valid.view(B, N, D, H, W)


def _normalising_luts(
    mean_3: np.ndarray, std_3: np.ndarray, dtype: torch.dtype
) -> tuple[list[np.ndarray], tuple[int, ...]]:
    """Per RGB channel the 256-entry uint16 table (``dtype``'s bits) of ``(v - mean) / std``, and the border value.

    Each entry is computed in float32 and rounded once to ``dtype``, as the
    normalised float32 warp would be; the channel's rounded mean, which is
    also the border value, maps to exactly 0 (a sample outside the source
    is 0, as on the float path). The border value is the rounded means and
    alpha 0.
    """
    v = np.arange(256, dtype=np.float32)
    border = np.clip(np.rint(mean_3), 0, 255).astype(np.int64)
    tables = []
    for c in range(3):
        table = (v - np.float32(mean_3[c])) / np.float32(std_3[c])
        table[border[c]] = 0.0
        tables.append(torch.from_numpy(table).to(dtype).view(torch.int16).numpy().view(np.uint16))
    return tables, (*(int(b) for b in border), 0)


def _warp_planes_cv2_u8(
    images_vhw3: np.ndarray, mean_v3: np.ndarray, std_v3: np.ndarray, M_vd33: np.ndarray, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`warp_images_to_planes` on the CPU: each plane warped in uint8, then normalised into ``dtype``.

    OpenCV warps the RGBA source (alpha 255, the border its rounded means
    and alpha 0) into a uint8 scratch plane; its channels are split, each
    RGB channel goes through its view's table (:func:`_normalising_luts`,
    a one-channel ``cv2.LUT``: 22 us a 320x240 channel, against 150 us for
    a four-channel table over the RGBA plane), and ``cv2.merge``
    interleaves them with a fourth channel of zeros into the 16-bit
    buffer. A sample is valid where its alpha is 255. Source, scratch and
    output plane (0.3, 0.3 and 0.6 MB at 320x240) stay in a 2 MB L2 cache,
    where the float32 warp's 1.2 MB source and scratch do not.

    Args:
        images_vhw3: (V, H, W, 3) uint8 RGB sources.
        mean_v3: their float32 (V, 3) channel means (grey levels).
        std_v3: their float32 (V, 3) channel stds (grey levels).
        M_vd33: (V, D, 3, 3) float64 homographies, reference px -> source px; every plane
            point in front of its source camera.
        dtype: a 16-bit float dtype.

    Returns:
        The (V, D, H, W, 4) ``dtype`` buffer and the (V, D, H, W) bool valid mask.
    """
    V, H, W, _ = images_vhw3.shape
    D = M_vd33.shape[1]
    out = torch.empty(V, D, H, W, 4, dtype=dtype)
    valid = torch.empty(V, D, H, W, dtype=torch.bool)
    out_u16 = out.view(torch.int16).numpy().view(np.uint16)
    valid_np = valid.numpy().view(np.uint8)
    scratch_hw4 = np.empty((H, W, 4), dtype=np.uint8)
    channels_u8 = [np.empty((H, W), dtype=np.uint8) for _ in range(4)]
    channels_u16 = [np.empty((H, W), dtype=np.uint16) for _ in range(3)] + [np.zeros((H, W), dtype=np.uint16)]
    for v in range(V):
        tables, border = _normalising_luts(mean_v3[v], std_v3[v], dtype)
        src_hw4 = cv2.cvtColor(images_vhw3[v], cv2.COLOR_RGB2RGBA)  # alpha 255
        for d in range(D):
            cv2.warpPerspective(
                src_hw4,
                M_vd33[v, d],
                (W, H),
                dst=scratch_hw4,
                flags=_CV2_FLAGS,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=border,
            )
            cv2.split(scratch_hw4, channels_u8)
            for c in range(3):
                cv2.LUT(channels_u8[c], tables[c], dst=channels_u16[c])
            cv2.merge(channels_u16, out_u16[v, d])
            cv2.compare(channels_u8[3], 254, cv2.CMP_GT, dst=valid_np[v, d])  # type: ignore[call-overload]
    np.bitwise_and(valid_np, 1, out=valid_np)  # 255 -> 1
    return out, valid


def warp_images_to_planes(
    src: SourceImages,
    K_b33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    depths_d: torch.Tensor,
    K_src_bn33: torch.Tensor | None = None,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`warp_to_planes` of normalised source images, read from their uint8 originals where it can.

    On the CPU for a 16-bit ``dtype`` each plane is warped in uint8 and
    normalised through a table (:func:`_warp_planes_cv2_u8`): the samples
    are OpenCV's uint8 bilinear ones (rounded to whole grey levels)
    normalised and rounded once to ``dtype``, and a sample is valid where
    less than 1/510 of its footprint lies outside the source (alpha 255),
    against 1e-4 on the float path. The rounding costs up to a grey level,
    ``1 / std`` in normalised units, so a view with a channel std below
    :data:`_MIN_UINT8_STD` grey levels (a dark or flat image) takes the
    float path. Elsewhere, and for a plane point behind a source camera,
    this is :func:`warp_to_planes` of ``src.normalised_bn3hw``. Arguments
    and returns as for :func:`warp_to_planes`.
    """
    if (
        src.images_bnhw3.device.type == "cpu"
        and dtype.itemsize == 2
        and dtype.is_floating_point
        and float(src.std_bn3.min()) >= _MIN_UINT8_STD
    ):
        B, N, H, W, _ = src.images_bnhw3.shape
        H_bnd33 = _cv2_homographies(K_b33, src_T_ref_bn44, depths_d, K_src_bn33)
        if _in_front(H_bnd33, H, W):
            D = H_bnd33.shape[2]
            out, valid = _warp_planes_cv2_u8(
                src.images_bnhw3.reshape(B * N, H, W, 3).numpy(),
                src.mean_bn3.reshape(B * N, 3).numpy(),
                src.std_bn3.reshape(B * N, 3).numpy(),
                H_bnd33.reshape(B * N, D, 3, 3),
                dtype,
            )
            return _rgb_view(out.view(B, N, D, H, W, 4)), valid.view(B, N, D, H, W)
    return warp_to_planes(src.normalised_bn3hw, K_b33, src_T_ref_bn44, depths_d, K_src_bn33, dtype)


def _rgb_view(rgbw_bndhw4: torch.Tensor) -> torch.Tensor:
    """The (B, N, D, 3, H, W) view of an OpenCV warp's (B, N, D, H, W, 4) buffer; :func:`rgbw_buffer` inverts it."""
    return rgbw_bndhw4[..., :3].permute(0, 1, 2, 5, 3, 4)


def rgbw_buffer(warped_bnd3hw: torch.Tensor) -> torch.Tensor | None:
    """The (B, N, D, H, W, 4) buffer (any dtype) behind an OpenCV warp, else None.

    That is a warp from :func:`_warp_planes_cv2` (fourth channel: the valid sign) or :func:`_warp_planes_cv2_u8`
    (fourth channel: zeros).
    """
    B, N, D, C, H, W = warped_bnd3hw.shape
    strides = (N * D * H * W * 4, D * H * W * 4, H * W * 4, 1, W * 4, 4)
    if C != 3 or warped_bnd3hw.stride() != strides or warped_bnd3hw.storage_offset() != 0:
        return None
    return warped_bnd3hw.as_strided((B, N, D, H, W, 4), (strides[0], strides[1], strides[2], W * 4, 4, 1))


def warp_to_planes(
    src_bnchw: torch.Tensor,
    K_b33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    depths_d: torch.Tensor,
    K_src_bn33: torch.Tensor | None = None,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Warp every source image through every plane into the reference view.

    Sampling is bilinear with zero padding (``grid_sample``'s
    ``padding_mode="zeros"``, ``align_corners=False``): a sample whose
    footprint misses the source is zero, and one less than a pixel outside
    the outermost pixel centres blends the edge with zero (it is not valid).
    On the CPU outside autograd OpenCV warps each plane
    (:func:`_warp_planes_cv2`); elsewhere, and for a plane point behind the
    source camera, one batched ``grid_sample`` does all (B, N, D) warps
    (:func:`_warp_planes_grid`). The two agree within 2e-4 of the image's
    values.

    Args:
        src_bnchw: (B, N, C, H, W) float32 source (neighbour) images, any C (RGB: ``bn3hw``).
        K_b33: (B, 3, 3) intrinsics (px) for this image size.
        src_T_ref_bn44: (B, N, 4, 4) reference-to-source poses (m).
        depths_d: (D,) plane depths (m).
        K_src_bn33: optional (B, N, 3, 3) source intrinsics (px); default ``K_b33``.
        dtype: of the warped samples: float32, or bfloat16 / float16 for a network that runs in it
            (each sample computed in float32 and rounded once).

    Returns:
        warped_bndchw: (B, N, D, C, H, W), zero where the sample's footprint misses the source.
        valid_bndhw: (B, N, D, H, W) bool, True where the sample lies within the
            source's outermost pixel centres (all four taps in the image) and in
            front of its camera.
    """
    if src_bnchw.dim() != 5:
        raise ValueError(f"src_bnchw: expected (B, N, C, H, W), got {tuple(src_bnchw.shape)}")
    if src_bnchw.device.type == "cpu" and src_bnchw.dtype == torch.float32 and not src_bnchw.requires_grad:
        fast = _warp_planes_cv2(src_bnchw, _cv2_homographies(K_b33, src_T_ref_bn44, depths_d, K_src_bn33), dtype)
        if fast is not None:
            return fast
    warped, valid = _warp_planes_grid(src_bnchw, K_b33, src_T_ref_bn44, depths_d, K_src_bn33)
    return warped.to(dtype), valid


def _warp_planes_grid(
    src_bnchw: torch.Tensor,
    K_b33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    depths_d: torch.Tensor,
    K_src_bn33: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`warp_to_planes` with tensor ops and one ``grid_sample`` (any device, autograd).

    The sample positions are computed per coordinate on contiguous
    (B*N, D, H*W) planes, ``H_i p = A p + b / d_i`` with ``A p`` made once per
    pixel: elementwise float32 products only (no matrix-multiply kernel, whose
    choice could depend on memory alignment or threads), a few passes in all.
    Samples behind the source camera point far outside it, so zero padding
    gives zero there with no separate masking pass.
    """
    B, N, C, H, W = src_bnchw.shape
    D = depths_d.numel()
    pix_2p, to_grid_33, lims = _grid_constants(H, W, src_bnchw.device)
    # The pixel -> grid_sample normalisation is folded into A and b (float64, 3x3 per view).
    A, b = plane_sweep_affine(
        K_b33.to(torch.float64), src_T_ref_bn44.to(torch.float64), None if K_src_bn33 is None else K_src_bn33
    )
    to_grid = to_grid_33.to(A)
    A = (to_grid @ A).reshape(B * N, 3, 3, 1, 1).to(torch.float32)  # rows: grid x, grid y, z
    b = (to_grid @ b.unsqueeze(-1)).reshape(B * N, 3, 1, 1).to(torch.float32)
    x_1p, y_1p = pix_2p[0:1], pix_2p[1:2]
    inv_d = (1.0 / depths_d.to(torch.float64)).to(torch.float32).view(1, D, 1)
    z, gx, gy, g_abs, inside, grid = _workspace(B * N, D, H * W, src_bnchw.dtype, src_bnchw.device)

    def coordinate(row: int, out: torch.Tensor) -> torch.Tensor:
        """(B*N, D, H*W) into ``out``: row ``row`` of ``A p + b / d_i``."""
        ap = A[:, row, 0] * x_1p + A[:, row, 1] * y_1p + A[:, row, 2]  # BN 1 P
        return torch.addcmul(ap, inv_d, b[:, row], out=out)

    coordinate(2, z)
    in_front = z > _MIN_Z
    valid = in_front.clone()
    inv_z = z.reciprocal_()
    coordinate(0, gx).mul_(inv_z)
    coordinate(1, gy).mul_(inv_z)
    for g, lim in zip((gx, gy), lims):
        valid &= torch.le(torch.abs(g, out=g_abs), lim, out=inside)  # False for NaN
    behind = torch.logical_not(in_front, out=inside)
    for i, g in enumerate((gx, gy)):
        grid[..., i] = g.clamp_(-4.0, 4.0).masked_fill_(behind, -4.0)  # zero beyond +-(1 + 2 / size)
    warped = F.grid_sample(
        src_bnchw.reshape(B * N, C, H, W),
        grid.view(B * N, D * H, W, 2),
        mode="bilinear",
        padding_mode="zeros",
        align_corners=False,
    )  # BN C DH W
    warped = warped.reshape(B, N, C, D, H, W).permute(0, 1, 3, 2, 4, 5)
    return warped, valid.reshape(B, N, D, H, W)
