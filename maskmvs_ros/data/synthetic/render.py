"""Vectorised ray casting of analytic scenes: exact z-depth, textured RGB.

The camera is a pinhole ``K_33`` (pixels, zero skew, pixel centres at integer
coordinates) with pose ``world_T_cam`` (optical frame: x right, y down,
z forward; metres). Pixel ``(u, v)`` looks along the camera ray
``((u - cx) / fx, (v - cy) / fy, 1)``; a hit at parameter ``t`` along that
ray has **z-depth t** (not ray length), which is what the renderer returns.

Each primitive is intersected only inside the image box that bounds its
projection, so small objects cost little. Colour is texture(metric UV) x tint
x Lambertian shading under the scene's fixed directional light, so a surface
point has the same colour from every view.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from maskmvs_ros.core.geometry.poses import check_intrinsics, check_pose
from maskmvs_ros.data.synthetic.scene import Scene
from maskmvs_ros.errors import GeometryError

__all__ = ["RayHits", "raycast", "shade", "render", "render_views", "to_uint8"]

_NEAR_M = 1e-3
_SIGNS_42 = np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]])  # rectangle corners in (u, v)


@dataclass(frozen=True)
class RayHits:
    """Result of :func:`raycast` for one view.

    Attributes:
        depth_hw: float32 z-depth in metres, NaN where no surface is hit
            within ``scene.max_depth``.
        surface_hw: int32 surface id per pixel, ``scene.n_surfaces`` for no hit.
        lu_hw, lv_hw: float32 metric surface coordinates of rectangle hits (m).
        K_33, world_T_cam: the camera that produced the hits.
    """

    depth_hw: np.ndarray
    surface_hw: np.ndarray
    lu_hw: np.ndarray
    lv_hw: np.ndarray
    K_33: np.ndarray
    world_T_cam: np.ndarray


@lru_cache(maxsize=16)
def _rays(fx: float, fy: float, cx: float, cy: float, height: int, width: int):
    """Camera-ray components: x (W,), y (H,) and |ray|^2 (H, W), float32."""
    x = ((np.arange(width, dtype=np.float64) - cx) / fx).astype(np.float32)
    y = ((np.arange(height, dtype=np.float64) - cy) / fy).astype(np.float32)
    rr = (x[None, :] ** 2 + y[:, None] ** 2 + 1.0).astype(np.float32)
    for a in (x, y, rr):
        a.flags.writeable = False
    return x, y, rr


def _camera(K_33: np.ndarray, height: int, width: int) -> tuple[float, float, float, float]:
    K = check_intrinsics(K_33)
    if abs(K[0, 1]) > 1e-9:
        raise GeometryError(f"K_33: skew must be 0 for the synthetic renderer, got {K[0, 1]}")
    if int(height) < 1 or int(width) < 1:
        raise GeometryError(f"image size: height and width must be >= 1, got {height}x{width}")
    return float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])


def _bbox(pts_n3: np.ndarray, cam, height: int, width: int) -> tuple[int, int, int, int] | None:
    """Pixel box (r0, r1, c0, c1) covering the projection of a convex point set, or None if empty."""
    fx, fy, cx, cy = cam
    z = pts_n3[:, 2]
    if np.all(z <= _NEAR_M):
        return None
    if np.any(z <= _NEAR_M):  # straddles the camera plane: be conservative
        return 0, height, 0, width
    u = fx * pts_n3[:, 0] / z + cx
    v = fy * pts_n3[:, 1] / z + cy
    c0, c1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, width)
    r0, r1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, height)
    if c0 >= c1 or r0 >= r1:
        return None
    return r0, r1, c0, c1


def raycast(scene: Scene, K_33: np.ndarray, world_T_cam: np.ndarray, height: int, width: int) -> RayHits:
    """Intersect every pixel ray with the scene (nearest hit wins).

    Args:
        scene: the scene.
        K_33: pinhole intrinsics in pixels.
        world_T_cam: (4, 4) camera-to-world pose, metres.
        height: image height in pixels.
        width: image width in pixels.
    """
    cam = _camera(K_33, height, width)
    T = check_pose(world_T_cam, "world_T_cam")
    tab = scene.tables
    x_w, y_h, rr_hw = _rays(*cam, int(height), int(width))
    R, o = T[:3, :3], T[:3, 3]
    far = np.float32(scene.max_depth)
    best = np.full((height, width), far, dtype=np.float32)
    surf = np.full((height, width), scene.n_surfaces, dtype=np.int32)
    lu = np.zeros((height, width), dtype=np.float32)
    lv = np.zeros((height, width), dtype=np.float32)
    # rectangles, transformed into the camera frame: p_cam = R^T (p_world - o)
    c_c = (tab["rect_c"] - o) @ R
    u_c, v_c, n_c = tab["rect_u"] @ R, tab["rect_v"] @ R, tab["rect_n"] @ R
    half = tab["rect_half"]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for i in range(len(scene.rects)):
            nc = float(n_c[i] @ c_c[i])
            if tab["rect_one_sided"][i] and nc >= 0.0:  # camera behind a one-sided face
                continue
            hu, hv = half[i]
            corners = c_c[i] + _SIGNS_42 @ np.stack([hu * u_c[i], hv * v_c[i]])
            box = _bbox(corners, cam, height, width)
            if box is None:
                continue
            r0, r1, c0, c1 = box
            x, y = x_w[c0:c1][None, :], y_h[r0:r1][:, None]
            n, u, v = n_c[i].astype(np.float32), u_c[i].astype(np.float32), v_c[i].astype(np.float32)
            t = np.float32(nc) / (n[0] * x + (n[1] * y + n[2]))
            a = t * (u[0] * x + (u[1] * y + u[2])) - np.float32(u @ c_c[i])
            b = t * (v[0] * x + (v[1] * y + v[2])) - np.float32(v @ c_c[i])
            bc = best[r0:r1, c0:c1]
            m = (t > _NEAR_M) & (t < bc) & (np.abs(a) <= hu) & (np.abs(b) <= hv)
            np.copyto(bc, t, where=m)
            surf[r0:r1, c0:c1][m] = i
            np.copyto(lu[r0:r1, c0:c1], a, where=m)
            np.copyto(lv[r0:r1, c0:c1], b, where=m)
        # spheres: |t ray - c|^2 = r^2 with ray = (x, y, 1), so t is z-depth
        cube = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=np.float64)
        for j, (c_w, radius) in enumerate(zip(tab["sph_c"], tab["sph_r"])):
            c = (c_w - o) @ R
            box = _bbox(c + radius * cube, cam, height, width)
            if box is None:
                continue
            r0, r1, c0, c1 = box
            x, y = x_w[c0:c1][None, :], y_h[r0:r1][:, None]
            rr = rr_hw[r0:r1, c0:c1]
            k0, k1, k2 = (np.float32(v) for v in c)
            rc = k0 * x + (k1 * y + k2)
            # discriminant r^2 |ray|^2 - |ray x c|^2: no cancellation for small, far spheres
            e0, e1, e2 = y * k2 - k1, k0 - x * k2, x * k1 - y * k0
            disc = np.float32(radius * radius) * rr - (e0 * e0 + e1 * e1 + e2 * e2)
            t = (rc - np.sqrt(disc)) / rr
            bc = best[r0:r1, c0:c1]
            m = (t > _NEAR_M) & (t < bc)  # NaN (ray misses) compares False
            np.copyto(bc, t, where=m)
            surf[r0:r1, c0:c1][m] = len(scene.rects) + j
    depth = np.where(surf < scene.n_surfaces, best, np.float32(np.nan))
    return RayHits(depth, surf, lu, lv, np.asarray(K_33, dtype=np.float64), T)


def _wrap(texel_hw: np.ndarray, size: int) -> np.ndarray:
    """Texel coordinate modulo the tile size, in [0, size] (np.mod is ~30x slower)."""
    return texel_hw - np.floor(texel_hw * np.float32(1.0 / size)) * np.float32(size)


def shade(scene: Scene, hits: RayHits) -> np.ndarray:
    """Colour of every pixel of ``hits``: float32 (H, W, 3) linear RGB in [0, 1]."""
    tab, size = scene.tables, scene.tables["tex_size"]
    surf = hits.surface_hw
    height, width = surf.shape
    cam = _camera(hits.K_33, height, width)
    x_w, y_h, rr_hw = _rays(*cam, height, width)
    R, o = hits.world_T_cam[:3, :3], hits.world_T_cam[:3, 3]
    lu, lv = hits.lu_hw, hits.lv_hw
    n_rect = len(scene.rects)
    sph_pix = np.nonzero((surf >= n_rect) & (surf < scene.n_surfaces)) if scene.spheres else None
    sph_shade = None
    if sph_pix is not None and sph_pix[0].size:  # metric (lon, lat) UV and per-pixel shading
        lu, lv = lu.copy(), lv.copy()
        rows, cols = sph_pix
        ids = surf[rows, cols] - n_rect
        d = hits.depth_hw[rows, cols].astype(np.float64)
        p_cam = np.stack([x_w[cols] * d, y_h[rows] * d, d], axis=1)
        p_w = p_cam @ R.T + o
        n_w = (p_w - tab["sph_c"][ids]) / tab["sph_r"][ids, None]
        n_w /= np.linalg.norm(n_w, axis=1, keepdims=True)
        r = tab["sph_r"][ids]
        lu[rows, cols] = r * np.arctan2(n_w[:, 1], n_w[:, 0])
        lv[rows, cols] = r * np.arcsin(np.clip(n_w[:, 2], -1.0, 1.0))
        sph_shade = (scene.ambient + (1.0 - scene.ambient) * np.maximum(n_w @ tab["light"], 0.0)).astype(np.float32)
    dens = np.take(tab["density"], surf)
    map_x = _wrap(lu * dens + np.take(tab["off_u"], surf), size)
    map_y = _wrap(lv * dens + np.take(tab["off_v"], surf), size) + np.take(tab["row0"], surf)
    tex = cv2.remap(tab["atlas"], map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    rgb = tex * np.take(tab["factor"], surf, axis=0)
    if sph_shade is not None:
        rgb[sph_pix] *= sph_shade[:, None]
    sky = surf == scene.n_surfaces
    if sky.any():  # brighter towards the horizon; depends on direction only (sky at infinity)
        Rz = R[2].astype(np.float32)  # world z of the camera axes
        elev = (Rz[0] * x_w[None, :] + (Rz[1] * y_h + Rz[2])[:, None]) / np.sqrt(rr_hw)
        sky_rgb = np.asarray(scene.sky_rgb, np.float32) * (1.0 - 0.25 * np.clip(elev, 0.0, 1.0))[:, :, None]
        np.copyto(rgb, sky_rgb, where=sky[:, :, None])
    return rgb


def render(
    scene: Scene, K_33: np.ndarray, world_T_cam: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """Render one view: float32 (H, W, 3) linear RGB in [0, 1] and float32 (H, W) z-depth in m (NaN = no hit)."""
    hits = raycast(scene, K_33, world_T_cam, height, width)
    return shade(scene, hits), hits.depth_hw


def to_uint8(rgb_hw3: np.ndarray) -> np.ndarray:
    """Quantise [0, 1] float RGB to uint8 (round to nearest, clip)."""
    return np.clip(np.rint(np.asarray(rgb_hw3) * 255.0), 0, 255).astype(np.uint8)


def render_views(
    scene: Scene,
    K_33: np.ndarray,
    poses_n44: np.ndarray,
    height: int | None = None,
    width: int | None = None,
    as_uint8: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Render noise-free views from several camera-to-world poses.

    Args:
        scene: the scene.
        K_33: intrinsics in pixels.
        poses_n44: (N, 4, 4) camera-to-world poses, metres.
        height: image height in pixels (default ``2 cy + 1``, a centred principal point).
        width: image width in pixels (default ``2 cx + 1``).
        as_uint8: quantise RGB to uint8 (else float32 linear RGB in [0, 1]).

    Returns:
        RGB (N, H, W, 3) and float32 z-depth (N, H, W) in m, NaN = no hit.
    """
    K = check_intrinsics(K_33)
    height = int(round(2 * K[1, 2] + 1)) if height is None else int(height)
    width = int(round(2 * K[0, 2] + 1)) if width is None else int(width)
    poses = np.asarray(poses_n44, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise GeometryError(f"poses_n44: expected shape (N, 4, 4), got {poses.shape}")
    rgb = np.empty((len(poses), height, width, 3), dtype=np.uint8 if as_uint8 else np.float32)
    depth = np.empty((len(poses), height, width), dtype=np.float32)
    for k, pose in enumerate(poses):
        img, depth[k] = render(scene, K, pose, height, width)
        rgb[k] = to_uint8(img) if as_uint8 else img
    return rgb, depth
