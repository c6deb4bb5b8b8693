"""Geometric truth of the synthetic renderer (maskmvs_ros.data.synthetic.render)."""

from __future__ import annotations

import numpy as np
import pytest

from maskmvs_ros.data.synthetic.render import raycast, render, render_views
from maskmvs_ros.data.synthetic.scene import Material, Scene, Sphere, fronto_parallel_plane_scene
from maskmvs_ros.data.synthetic.sequence import SyntheticConfig, pinhole_K, sequence_setup
from maskmvs_ros.data.synthetic.textures import TextureKind, make_texture
from maskmvs_ros.data.synthetic.trajectories import camera_poses
from maskmvs_ros.errors import GeometryError


def _rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    return camera_poses(np.zeros((1, 3)), np.array([rz]), np.array([ry]), np.array([rx]))[0, :3, :3]


def _pose(R_33: np.ndarray, t_3) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_33, t_3
    return T


def reprojection_agreement(depth_a, depth_b, K_33, world_T_a, world_T_b, tol=0.01):
    """Warp A's GT depth into B; return (agreeing / mutually visible, mutually visible / candidates, candidates).

    Candidates: A pixels with depth that project inside B onto a 2x2 cell of
    valid B depths without a depth discontinuity (cell max/min <= 1 + tol);
    B's depth there is interpolated bilinearly in inverse depth (exact on
    planes). A point that lands more than ``tol`` *behind* B's surface is
    occluded in B (not mutually visible); every other candidate is mutually
    visible and must agree within ``tol``. A point in front of B's surface is
    a real error (B would have seen it), so geometric bugs cannot hide as
    occlusions, and the visible fraction is returned to be checked too.
    """
    h, w = depth_a.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    ok = np.isfinite(depth_a)
    d = depth_a[ok].astype(np.float64)
    rays = np.linalg.inv(K_33) @ np.stack([u[ok], v[ok], np.ones_like(d)])
    b_T_a = np.linalg.inv(world_T_b) @ world_T_a
    p = b_T_a[:3, :3] @ (rays * d) + b_T_a[:3, 3:4]
    z = p[2]
    ub = K_33[0, 0] * p[0] / z + K_33[0, 2]
    vb = K_33[1, 1] * p[1] / z + K_33[1, 2]
    inside = (z > 0) & (ub >= 0) & (ub <= w - 1) & (vb >= 0) & (vb <= h - 1)
    ub, vb, z = ub[inside], vb[inside], z[inside]
    x0 = np.minimum(np.floor(ub).astype(int), w - 2)
    y0 = np.minimum(np.floor(vb).astype(int), h - 2)
    fx, fy = ub - x0, vb - y0
    cell = np.stack([depth_b[y0, x0], depth_b[y0, x0 + 1], depth_b[y0 + 1, x0], depth_b[y0 + 1, x0 + 1]])
    cell = cell.astype(np.float64)
    smooth = np.all(np.isfinite(cell), axis=0)
    smooth[smooth] = cell[:, smooth].max(0) <= (1 + tol) * cell[:, smooth].min(0)
    inv = 1.0 / cell[:, smooth]
    fx, fy, z = fx[smooth], fy[smooth], z[smooth]
    inv_b = (inv[0] * (1 - fx) + inv[1] * fx) * (1 - fy) + (inv[2] * (1 - fx) + inv[3] * fx) * fy
    rel = z * inv_b - 1.0  # (z_pred - z_B) / z_B
    visible = rel <= tol
    agree = np.abs(rel) <= tol
    n_cand = int(smooth.sum())
    return agree[visible].mean(), visible.mean(), n_cand


@pytest.mark.parametrize("trajectory,gap", [("handheld", 8), ("forward", 3), ("sideways", 4), ("rotation", 6)])
def test_gt_depth_reprojects_between_views(trajectory: str, gap: int) -> None:
    config = SyntheticConfig(width=96, height=72, frames=gap + 1, trajectory=trajectory, seed=11)
    scene, traj, K = sequence_setup(config)
    poses = traj.poses(gap + 1)[[0, gap]]
    _, depth = render_views(scene, K, poses)
    agree, visible, n_cand = reprojection_agreement(depth[0], depth[1], K, poses[0], poses[1])
    assert n_cand > 0.5 * depth[0].size
    assert visible > 0.9
    assert agree >= 0.99
    # the check is sensitive: ray length instead of z-depth fails it
    v, u = np.mgrid[0:72, 0:96]
    ray_len = depth[0] * np.sqrt(((u - K[0, 2]) / K[0, 0]) ** 2 + ((v - K[1, 2]) / K[1, 1]) ** 2 + 1)
    bad_agree, bad_visible, _ = reprojection_agreement(ray_len, depth[1], K, poses[0], poses[1])
    assert bad_agree * bad_visible < 0.9


def test_tiny_sphere_lands_where_the_pinhole_model_says() -> None:
    K = np.array([[210.0, 0.0, 41.3], [0.0, 190.0, 29.6], [0.0, 0.0, 1.0]])
    world_T_cam = _pose(_rotation(0.2, -0.4, 1.1), (0.5, -1.2, 1.7))
    X_cam = np.array([0.31, -0.22, 2.6])
    X_world = world_T_cam[:3, :3] @ X_cam + world_T_cam[:3, 3]
    radius = 0.012
    tile = make_texture(TextureKind.NOISE, np.random.default_rng(0), 32)
    scene = Scene((), (Sphere("dot", tuple(X_world), radius, 0),), (Material(0, 100.0),), (tile,))
    hits = raycast(scene, K, world_T_cam, 64, 80)
    rows, cols = np.nonzero(np.isfinite(hits.depth_hw))
    assert 3 <= rows.size <= 60
    u_exp = K[0, 0] * X_cam[0] / X_cam[2] + K[0, 2]
    v_exp = K[1, 1] * X_cam[1] / X_cam[2] + K[1, 2]
    assert abs(cols.mean() - u_exp) < 0.5 and abs(rows.mean() - v_exp) < 0.5
    # the pixel nearest the centre: exact ray-sphere z-depth
    r, c = int(round(v_exp)), int(round(u_exp))
    ray = np.array([(c - K[0, 2]) / K[0, 0], (r - K[1, 2]) / K[1, 1], 1.0])
    b, cc = ray @ X_cam, X_cam @ X_cam - radius**2
    z_exact = (b - np.sqrt(b * b - (ray @ ray) * cc)) / (ray @ ray)
    assert hits.depth_hw[r, c] == pytest.approx(z_exact, rel=1e-5)
    assert X_cam[2] - radius - 1e-3 < hits.depth_hw[r, c] < X_cam[2]


def test_fronto_parallel_plane_has_constant_z_depth_not_ray_length() -> None:
    world_T_cam = _pose(_rotation(0.3, 0.1, -0.7), (1.0, 2.0, 0.5))
    scene = fronto_parallel_plane_scene(2.5, "checker", world_T_cam=world_T_cam)
    K = pinhole_K(64, 48, 40.0)  # wide: corner rays are 45 deg off-axis
    rgb, depth = render(scene, K, world_T_cam, 48, 64)
    assert np.all(np.isfinite(depth))
    np.testing.assert_allclose(depth, 2.5, rtol=1e-5)
    assert rgb.shape == (48, 64, 3) and rgb.dtype == np.float32
    assert 0.0 <= rgb.min() and rgb.max() <= 1.0
    # seen from behind (one-sided, faces the camera), the plane is invisible
    behind = world_T_cam.copy()
    behind[:3, 3] += 5.0 * world_T_cam[:3, 2]
    assert np.all(np.isnan(render(scene, K, behind, 48, 64)[1]))


def test_same_surface_point_has_the_same_colour_from_two_views() -> None:
    scene = fronto_parallel_plane_scene(2.0, "noise", seed=3)
    K = pinhole_K(80, 60, 70.0)
    a, b = np.eye(4), _pose(np.eye(3), (0.1, 0.0, 0.0))  # pure x shift: disparity f * 0.1 / 2 = 3.5 px
    rgb, depth = render_views(scene, K, np.stack([a, b]), as_uint8=False)
    shift = 3.5
    cols = np.arange(10, 70)
    from_b = np.stack([np.interp(cols - shift, np.arange(80), rgb[1][30, :, ch]) for ch in range(3)], axis=1)
    np.testing.assert_allclose(rgb[0][30, cols], from_b, atol=0.02)


def test_outdoor_sky_has_nan_depth_and_sky_colour() -> None:
    scene = Scene.sample(np.random.default_rng(5), "outdoor", n_objects=0)
    K = pinhole_K(40, 30, 30.0)
    looking_up = camera_poses(np.array([[0.0, 0.0, 1.6]]), np.zeros(1), np.array([-1.4]), np.zeros(1))[0]
    rgb, depth = render(scene, K, looking_up, 30, 40)
    sky = np.isnan(depth)
    assert sky.mean() > 0.9
    assert np.all(rgb[sky] <= np.asarray(scene.sky_rgb, np.float32) + 1e-6)
    assert np.all(rgb[sky][:, 2] > rgb[sky][:, 0])  # blue-ish


def test_render_views_shapes_and_errors() -> None:
    scene = fronto_parallel_plane_scene(1.0, "stripes")
    K = pinhole_K(32, 24, 30.0)
    rgb, depth = render_views(scene, K, np.stack([np.eye(4)] * 3))
    assert rgb.shape == (3, 24, 32, 3) and rgb.dtype == np.uint8
    assert depth.shape == (3, 24, 32) and depth.dtype == np.float32
    with pytest.raises(GeometryError, match="poses_n44"):
        render_views(scene, K, np.eye(4))
    with pytest.raises(GeometryError, match="world_T_cam"):
        render(scene, K, np.full((4, 4), np.nan), 24, 32)
    skewed = K.copy()
    skewed[0, 1] = 0.5
    with pytest.raises(GeometryError, match="skew"):
        render(scene, skewed, np.eye(4), 24, 32)
