"""Scale from parallax: the factor on a depth map that best explains the neighbours' pixels, per frame or per cell.

A network that has learnt what rooms usually look like can read a scene's
shape well and its scale wrongly (the demo's rooms: sc-inv 0.08 at a scale
of 1.22). The poses fix the scale: with the depth of every pixel multiplied
by ``s``, each neighbour's pixel lands at ``A p + b rho(p) / s`` (the plane
sweep's map, :func:`~maskmvs_ros.core.geometry.warp.plane_sweep_affine`,
with the pixel's own inverse depth ``rho`` in m^-1). For a grid of scales
this samples the neighbours and scores the photometric error against the
reference (truncated L1 on the more textured half of the pixels that every
scale sees inside a neighbour). The error is that of locally normalised grey
images (:func:`local_normalise`: each pixel minus its window's mean, over
the window's contrast), a ZNCC-like cost that a change of exposure, gain or
vignetting between the views does not move, and that a bare floor's faint
texture can still score. The scale of the least
error, refined by a parabola in log scale, is the frame's; at the grid's
ends, or where the error curve is flat, the frame keeps scale 1.

With a grid of cells (:attr:`ScaleFit.grid_hw`, default 6 x 8) each cell's
pixels also give the cell its own error curve and scale, which moves the
frame's scale there in proportion to the cell's evidence ``e``: the weight
``e / (e + prior_pixels)``, with ``e = n * gain / gain_ref`` for ``n``
scored pixels whose mean error drops by ``gain`` (relative) from the
frame's factor to the cell's own minimum (``e = n`` with ``gain_ref`` 0).
A cell whose own factor explains its pixels barely better than the frame's
(a shallow curve: blur, noise, pose error) then moves the frame's factor
less than one with a deep minimum over as many pixels. The cells' log factors,
upsampled bilinearly, make a smooth factor map that fixes the low-frequency
part of what the network got wrong (a far wall read too near, a floor's
slope) from parallax.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from maskmvs_ros.core.geometry.warp import _grid_constants, plane_sweep_affine

__all__ = [
    "ScaleFit",
    "box_mean",
    "is_gain_ref",
    "is_window",
    "local_normalise",
    "photometric_scale",
    "photometric_scale_map",
]


def is_window(window: object) -> bool:
    """Whether ``window`` is a local normalisation window (px): 0 (off) or an odd integer in [3, 63]."""
    return type(window) is int and (window == 0 or (3 <= window <= 63 and window % 2 == 1))


def is_gain_ref(gain_ref: object) -> bool:
    """Whether ``gain_ref`` is a cells' evidence reference gain: 0 (off) or a relative drop in [0.001, 1]."""
    return (
        isinstance(gain_ref, (int, float)) and type(gain_ref) is not bool and (gain_ref == 0 or 1e-3 <= gain_ref <= 1.0)
    )


class ScaleFit:
    """The search of :func:`photometric_scale_map`: log-uniform scales ``1 / range .. range``, steps of about 3.7%.

    Args:
        scale_range: the largest factor searched either way (> 1), e.g. 1.6 for 0.625-1.6.
        log_step: the grid's step in log scale (0.036: 3.7%); the grid always holds 1.
        truncate: the photometric error's truncation, in the compared images' units (local contrasts with
            ``window``, else per-image standard deviations).
        min_gain: the least relative drop of the error from scale 1 that counts as a fit (frame and cells).
        max_pixels: the most pixels scored with one factor per frame (evenly spread over the more textured half).
        grid_hw: cells (rows, columns), each with its own factor; (1, 1) is one factor per frame.
        prior_pixels: the evidence (scored pixels, each weighted by the cell's gain over ``gain_ref``) at which a
            cell's own scale counts half against the frame's.
        gain_ref: the relative drop of a cell's error from the frame's factor to the cell's own minimum at
            which its scored pixels count at face value (twice the drop: twice the evidence); 0: every scored
            pixel counts 1, whatever the drop (sessions 16-17).
        grid_max_pixels: the most pixels scored with more than one cell (the frame's factor uses the same pixels).
        window: the local normalisation's window (px at the depth map's size, odd; 0: the images as given).
        contrast_floor: the local normalisation's least contrast, in per-image standard deviations.
    """

    def __init__(
        self,
        scale_range: float = 1.6,
        log_step: float = 0.036,
        truncate: float = 1.0,
        min_gain: float = 0.04,
        max_pixels: int = 2048,
        grid_hw: tuple[int, int] = (6, 8),
        prior_pixels: float = 50.0,
        grid_max_pixels: int = 8192,
        window: int = 9,
        contrast_floor: float = 0.03,
        gain_ref: float = 0.1,
    ) -> None:
        if not (scale_range > 1.0 and math.isfinite(scale_range)):
            raise ValueError(f"scale_range: must be a finite factor above 1, got {scale_range}")
        if len(grid_hw) != 2 or not all(type(n) is int and 1 <= n <= 64 for n in grid_hw):
            raise ValueError(f"grid_hw: must be two integers in [1, 64] (rows, columns), got {grid_hw}")
        if not 1.0 <= prior_pixels <= 1e6:
            raise ValueError(f"prior_pixels: must be a pixel count in [1, 1e6], got {prior_pixels}")
        if not 0.0 <= min_gain < 1.0:
            raise ValueError(f"min_gain: must be a relative drop in [0, 1), got {min_gain!r}")
        if not is_window(window):
            raise ValueError(f"window: must be 0 (off) or an odd integer in [3, 63] px, got {window!r}")
        if isinstance(contrast_floor, bool) or not 1e-4 <= contrast_floor <= 10.0:
            raise ValueError(f"contrast_floor: must be in [1e-4, 10] (normalised units), got {contrast_floor!r}")
        if not is_gain_ref(gain_ref):
            raise ValueError(f"gain_ref: must be 0 (off) or a relative drop in [0.001, 1], got {gain_ref!r}")
        self.window, self.contrast_floor, self.gain_ref = window, float(contrast_floor), float(gain_ref)
        half = max(1, math.ceil(math.log(scale_range) / log_step))
        self.scale_range, self.steps, self.truncate, self.min_gain = scale_range, 2 * half + 1, truncate, min_gain
        self.max_pixels, self.grid_max_pixels = max_pixels, grid_max_pixels
        self.grid_hw = (grid_hw[0], grid_hw[1])
        self.prior_pixels = float(prior_pixels)
        self.log_scales_s = torch.arange(-half, half + 1, dtype=torch.float64) * (math.log(scale_range) / half)
        self._log_scales_by_device: dict[torch.device, torch.Tensor] = {}

    def log_scales_on(self, device: torch.device) -> torch.Tensor:
        """:attr:`log_scales_s` (float64) on ``device``, copied once per device."""
        if device not in self._log_scales_by_device:
            self._log_scales_by_device[device] = self.log_scales_s.to(device)
        return self._log_scales_by_device[device]

    @property
    def per_frame(self) -> bool:
        """One factor per frame (a 1 x 1 grid)."""
        return self.grid_hw == (1, 1)


def local_normalise(gray_xhw: torch.Tensor, window: int, floor: float) -> torch.Tensor:
    """Grey images (..., H, W) locally normalised: each pixel minus its window's mean, over the window's contrast.

    The contrast is the root mean square of that difference over the window,
    plus ``floor`` (in the images' units: per-image standard deviations for
    normalised images), so that a flat region stays near 0 instead of
    amplifying its noise without bound. The windows are ``window`` x
    ``window`` px, cut at the image's edges.
    """
    shape = gray_xhw.shape
    x = gray_xhw.reshape(-1, *shape[-2:])
    detail = x - box_mean(x, window)
    contrast = box_mean(detail * detail, window).clamp_min_(0.0).sqrt_()  # rounding can leave -1e-12
    return (detail / contrast.add_(floor)).reshape(shape)


def box_mean(x_nhw: torch.Tensor, window: int) -> torch.Tensor:
    """The mean of every ``window`` x ``window`` px window (odd) of images (N, H, W), cut at the image's edges.

    The same as ``avg_pool2d`` with ``count_include_pad=False``, from a float64 integral image (a tenth of
    its time on a CPU core at 160x128, and as exact).
    """
    H, W = x_nhw.shape[-2:]
    p = window // 2
    c = F.pad(x_nhw.double(), (p + 1, p, p + 1, p)).cumsum_(-1).cumsum_(-2)
    sums = c[:, window:, window:] - c[:, :-window, window:] - c[:, window:, :-window] + c[:, :-window, :-window]
    ys, xs = torch.arange(H, device=x_nhw.device), torch.arange(W, device=x_nhw.device)
    rows = (ys + p).clamp_max(H - 1) - (ys - p).clamp_min(0) + 1  # each window's height after the cut
    cols = (xs + p).clamp_max(W - 1) - (xs - p).clamp_min(0) + 1
    return (sums / (rows[:, None] * cols[None, :])).to(x_nhw.dtype)


def _textured_pixels(gray_hw: torch.Tensor, max_pixels: int, fixed_size: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat indices (P,) of at most ``max_pixels`` evenly spread pixels with a gradient above the median; (P,): real.

    A gradient of 1e-6 or less (a flat region, where :func:`box_mean`'s rounding is all there is) never counts.
    The pixels are every ``ceil(n / max_pixels)``-th of the ``n`` above the median, in raster order. With
    ``fixed_size`` (on CUDA, where ``torch.nonzero`` waits for the GPU) ``P`` is ``min(max_pixels, H W // 2)``
    whatever ``n``: the chosen pixels first, then slots marked False in the second tensor; otherwise ``P`` is
    their number and every slot is real.
    """
    gx = F.pad(gray_hw[:, 1:] - gray_hw[:, :-1], (0, 1, 0, 0)).abs()
    gy = F.pad(gray_hw[1:, :] - gray_hw[:-1, :], (0, 0, 0, 1)).abs()
    mag = (gx + gy).flatten()
    above = mag > mag.median().clamp_min(1e-6)  # at most H W // 2 pixels
    rank = above.cumsum(0) - 1  # each pixel's place among them
    stride = rank[-1].clamp_min(0).div(max_pixels, rounding_mode="floor").add_(1)  # ceil(n / max_pixels), n = 0: 1
    chosen = above & (rank % stride == 0)
    if not fixed_size:
        idx = torch.nonzero(chosen).flatten()
        return idx, torch.ones_like(idx, dtype=torch.bool)
    slots = min(max_pixels, mag.numel() // 2)
    order = torch.arange(mag.numel(), device=mag.device)
    idx = torch.where(chosen, order, order + mag.numel()).topk(slots, largest=False, sorted=True).indices
    return idx, chosen[idx]


def _errors(
    ap_n3p: torch.Tensor,
    b_n3: torch.Tensor,
    rho_sp: torch.Tensor,
    src_n1hw: torch.Tensor,
    ref_p: torch.Tensor,
    truncate: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Truncated |error| (N, S, P) at ``A p + b rho`` in each neighbour, and (N, 1, P): inside at every scale.

    A pixel's samples over the scales lie on one image segment (``A p + b rho`` is linear in ``rho``), so it
    is inside the image and in front of the camera at every scale when it is at the first and the last.
    """
    H, W = src_n1hw.shape[-2:]
    ends = [0, rho_sp.shape[0] - 1]

    def row(r: int) -> torch.Tensor:  # (N, S, P): row r of A p + b rho
        return torch.addcmul(ap_n3p[:, r, None, :], b_n3[:, r, None, None], rho_sp.unsqueeze(0))

    z = row(2)
    inside = (z[:, ends] > 1e-6).all(dim=1, keepdim=True)
    inv_z = z.clamp_min_(1e-6).reciprocal_()
    grid = torch.empty(*z.shape, 2, device=z.device)
    for r, size in ((0, W), (1, H)):
        g = torch.mul(row(r), inv_z, out=grid[..., r])
        inside &= (g[:, ends].abs() <= 1.0 - 1.0 / size).all(dim=1, keepdim=True)  # NaN: outside
    grid.clamp_(-2.0, 2.0)
    sampled = F.grid_sample(src_n1hw, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return sampled[:, 0].sub_(ref_p).abs_().clamp_max_(truncate), inside


def _curve_minima(c_gs: torch.Tensor, fit: ScaleFit) -> tuple[torch.Tensor, torch.Tensor]:
    """Log scale (G,) at the minimum of each error curve (G, steps), refined by a parabola, and (G,): clear minimum.

    A minimum is clear when it lies inside the grid and is at least
    :attr:`ScaleFit.min_gain` (relative) below the error at scale 1.
    """
    S = c_gs.shape[1]
    k = torch.argmin(c_gs, dim=1)
    kc = k.clamp(1, S - 2)
    lo, m0, hi = (c_gs.gather(1, (kc + d)[:, None])[:, 0] for d in (-1, 0, 1))
    mid = c_gs[:, S // 2]
    clear = (k > 0) & (k < S - 1) & (mid > 0) & (mid - m0 >= fit.min_gain * mid)
    denom = lo - 2 * m0 + hi
    offset = torch.where(denom > 0, 0.5 * (lo - hi) / denom.clamp_min(1e-12), torch.zeros_like(denom))
    step = float(fit.log_scales_s[1] - fit.log_scales_s[0])
    return fit.log_scales_on(c_gs.device)[kc] + offset.clamp(-0.5, 0.5) * step, clear


def photometric_scale(
    ref_b3hw: torch.Tensor,
    src_bn3hw: torch.Tensor,
    K_b33: torch.Tensor,
    K_src_bn33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    inv_depth_b1hw: torch.Tensor,
    fit: ScaleFit,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The one factor (B,) on depth that best explains the neighbours, and the error curve (B, steps).

    ``ref_b3hw`` and ``src_bn3hw`` are normalised images at the depth map's
    size (H x W), ``K_*`` in px at that size, ``src_T_ref_bn44`` in m (the
    reference camera frame to each neighbour's), ``inv_depth_b1hw`` in m^-1.
    The error is that of the channel means (grey), locally normalised
    (:func:`local_normalise`) unless :attr:`ScaleFit.window` is 0, on at most
    :attr:`ScaleFit.max_pixels` of the more textured half of the pixels
    (:attr:`ScaleFit.grid_max_pixels` unless the grid is 1 x 1).
    A frame without a clear minimum inside the grid gets 1.
    """
    scale_b, curves_bs, _ = _fit(ref_b3hw, src_bn3hw, K_b33, K_src_bn33, src_T_ref_bn44, inv_depth_b1hw, fit, False)
    return scale_b, curves_bs


def photometric_scale_map(
    ref_b3hw: torch.Tensor,
    src_bn3hw: torch.Tensor,
    K_b33: torch.Tensor,
    K_src_bn33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    inv_depth_b1hw: torch.Tensor,
    fit: ScaleFit,
) -> torch.Tensor:
    """The factor map (B, 1, H, W) on depth: the frame's factor, moved in each cell towards the cell's own.

    Inputs as :func:`photometric_scale`. A cell's own scale (from the error
    curve of its scored pixels, each averaged over the neighbours that see
    it) counts with the weight ``e / (e + prior_pixels)`` for its evidence
    ``e``: its ``n`` pixels times the relative drop of its error from the
    frame's factor to its own minimum, over :attr:`ScaleFit.gain_ref` (``n``
    with ``gain_ref`` 0); 0 without a clear minimum or with fewer than 16 pixels. The
    cells' log factors are upsampled bilinearly to H x W. A 1 x 1 grid
    gives the frame's factor of :func:`photometric_scale` everywhere.
    """
    H, W = inv_depth_b1hw.shape[-2:]
    scale_b, _, cells_b1rc = _fit(
        ref_b3hw, src_bn3hw, K_b33, K_src_bn33, src_T_ref_bn44, inv_depth_b1hw, fit, not fit.per_frame
    )
    if cells_b1rc is None:
        return scale_b.view(-1, 1, 1, 1).expand(-1, 1, H, W)
    return F.interpolate(cells_b1rc, size=(H, W), mode="bilinear", align_corners=False).exp_()


def _gain_from(c_gs: torch.Tensor, log_s: torch.Tensor, fit: ScaleFit) -> torch.Tensor:
    """(G,): each error curve's (G, steps) relative drop from its value at log scale ``log_s`` to its least value.

    ``log_s`` is a 0-d tensor; the curves are interpolated linearly between the grid's scales (clamped to its ends).
    The drop is 0 where a curve is 0 at ``log_s``. The grid index stays on the device (no host sync on CUDA).
    """
    S = c_gs.shape[1]
    log_scales_s = fit.log_scales_on(c_gs.device)
    pos = ((log_s.to(log_scales_s.dtype) - log_scales_s[0]) / (log_scales_s[1] - log_scales_s[0])).clamp(0, S - 1)
    i0 = pos.floor().long().clamp_max(S - 2)
    frac = (pos - i0).to(c_gs.dtype)
    pair_g2 = c_gs.index_select(1, torch.stack([i0, i0 + 1]).reshape(2))  # a 0-d index would call .item()
    at = pair_g2[:, 0] * (1 - frac) + pair_g2[:, 1] * frac
    drop = (at - c_gs.min(dim=1).values).clamp_min(0)
    return torch.where(at > 0, drop / at.clamp_min(torch.finfo(at.dtype).tiny), torch.zeros_like(at))


def _fit(
    ref_b3hw: torch.Tensor,
    src_bn3hw: torch.Tensor,
    K_b33: torch.Tensor,
    K_src_bn33: torch.Tensor,
    src_T_ref_bn44: torch.Tensor,
    inv_depth_b1hw: torch.Tensor,
    fit: ScaleFit,
    cells: bool,
    fixed_size: bool | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """The frame's factor (B,), its error curve (B, steps), with ``cells`` the cells' log factors (B, 1, rows, cols).

    ``fixed_size`` (default: off the CPU) scores a fixed number of pixel slots (:func:`_textured_pixels`), so
    nothing waits for the device.
    """
    B, N, C, H, W = src_bn3hw.shape
    S = fit.steps
    dev = ref_b3hw.device
    A, b = plane_sweep_affine(K_b33.double(), src_T_ref_bn44.double(), K_src_bn33.double())  # (B, N, 3, 3), (B, N, 3)
    pix_2p, to_grid, _ = _grid_constants(H, W, dev)  # the warp's pixel centres and pixel -> grid_sample map
    A = (to_grid @ A).float()
    b = (to_grid @ b.unsqueeze(-1)).squeeze(-1).float()
    inv_s = torch.exp(-fit.log_scales_on(dev)).float()  # 1 / s
    ref_gray = ref_b3hw.float().mean(dim=1)  # (B, H, W)
    src_gray = src_bn3hw.float().mean(dim=2, keepdim=True)  # (B, N, 1, H, W)
    if fit.window:  # the textured half is then that of the locally normalised reference
        ref_gray = local_normalise(ref_gray, fit.window, fit.contrast_floor)
        src_gray = local_normalise(src_gray, fit.window, fit.contrast_floor)
    scale_b = torch.ones(B, dtype=torch.float32, device=dev)
    curves_bs = torch.zeros(B, S, dtype=torch.float32, device=dev)
    rows, cols = fit.grid_hw
    cells_b1rc = torch.zeros(B, 1, rows, cols, dtype=torch.float32, device=dev) if cells else None
    max_pixels = fit.max_pixels if fit.per_frame else fit.grid_max_pixels
    slots = dev.type != "cpu" if fixed_size is None else fixed_size
    for i in range(B):
        idx, real = _textured_pixels(ref_gray[i], max_pixels, slots)
        pix_3p = torch.cat([pix_2p[:, idx], torch.ones(1, idx.numel(), device=dev)])
        rho_sp = inv_depth_b1hw[i].reshape(-1)[idx].float().unsqueeze(0) * inv_s.unsqueeze(1)  # (S, P)
        err, use = _errors(A[i] @ pix_3p, b[i], rho_sp, src_gray[i], ref_gray[i].reshape(-1)[idx], fit.truncate)
        use &= real
        err.masked_fill_(~use, 0.0)
        c = (err.sum(dim=2) / use.sum(dim=2).clamp_min(1)).mean(dim=0).double()  # (S,): the neighbours' mean
        curves_bs[i] = c.float()
        log_frame, clear = _curve_minima(c[None], fit)
        fitted = clear[0] & (use.sum() >= 64)
        log_s = torch.where(fitted, log_frame[0], torch.zeros_like(log_frame[0]))  # no host sync (CUDA)
        scale_b[i] = log_s.exp()
        if cells_b1rc is None:
            continue
        seen_p = use.sum(dim=0)[0].double()  # (P,): the neighbours that see each pixel at every scale
        e_sp = err.sum(dim=0).double() / seen_p.clamp_min(1)  # (S, P): each pixel's mean over them (unseen: 0)
        cell_p = (idx // W * rows // H) * cols + (idx % W) * cols // W
        n_g = torch.zeros(rows * cols, dtype=torch.float64, device=dev).index_add_(0, cell_p, (seen_p > 0).double())
        sum_gs = torch.zeros(S, rows * cols, dtype=torch.float64, device=dev).index_add_(1, cell_p, e_sp).T
        c_gs = sum_gs / n_g.clamp_min(1)[:, None]
        log_g, clear_g = _curve_minima(c_gs, fit)
        e_g = n_g * (_gain_from(c_gs, log_s, fit) / fit.gain_ref) if fit.gain_ref else n_g  # the cells' evidence
        w_g = torch.where(clear_g & (n_g >= 16), e_g / (e_g + fit.prior_pixels), torch.zeros_like(n_g))
        cells_b1rc[i, 0] = (log_s + w_g * (log_g - log_s)).float().view(rows, cols)
    return scale_b, curves_bs, cells_b1rc
