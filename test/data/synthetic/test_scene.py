"""Procedural scenes and textures (maskmvs_ros.data.synthetic.scene / textures)."""

from __future__ import annotations

import numpy as np
import pytest

from maskmvs_ros.data.synthetic.render import raycast, render_views, shade
from maskmvs_ros.data.synthetic.scene import PROFILES, DepthProfile, Scene, fronto_parallel_plane_scene
from maskmvs_ros.data.synthetic.sequence import pinhole_K
from maskmvs_ros.data.synthetic.textures import TEXTURED_KINDS, TextureKind, gradient_energy, make_texture
from maskmvs_ros.data.synthetic.trajectories import camera_poses
from maskmvs_ros.errors import DataError

LOW_ENERGY_DN2 = 0.5  # mean squared gradient (8-bit DN / px)^2 below which a surface is "low-texture"
TEXTURED_ENERGY_DN2 = 5.0


def _scene_arrays(scene: Scene) -> list[np.ndarray]:
    t = scene.tables
    return [
        *scene.textures,
        t["rect_c"],
        t["rect_u"],
        t["rect_v"],
        t["rect_half"],
        t["sph_c"],
        t["sph_r"],
        t["factor"],
        t["density"],
        t["off_u"],
        t["off_v"],
        t["row0"],
    ]


def _views(z: float = 1.4) -> np.ndarray:
    """Six level views around the room centre, 60 deg apart."""
    yaw = np.linspace(0.0, 2 * np.pi, 6, endpoint=False)
    return camera_poses(np.tile([0.0, 0.0, z], (6, 1)), yaw, np.full(6, 0.2), np.zeros(6))


@pytest.mark.parametrize("profile", ["indoor", "outdoor"])
def test_same_seed_same_scene_bit_for_bit_and_different_seeds_differ(profile: str) -> None:
    a = Scene.sample(np.random.default_rng(4), profile, texture_size=64)
    b = Scene.sample(np.random.default_rng(4), profile, texture_size=64)
    c = Scene.sample(np.random.default_rng(5), profile, texture_size=64)
    assert a.rects == b.rects and a.spheres == b.spheres and a.materials == b.materials
    for x, y in zip(_scene_arrays(a), _scene_arrays(b), strict=True):
        assert x.tobytes() == y.tobytes()
    assert a.rects != c.rects
    K = pinhole_K(48, 36, 40.0)
    ra, da = render_views(a, K, _views(PROFILES[a.profile].eye_height)[:2])
    rc, dc = render_views(c, K, _views(PROFILES[c.profile].eye_height)[:2])
    rb, db = render_views(b, K, _views(PROFILES[b.profile].eye_height)[:2])
    assert ra.tobytes() == rb.tobytes() and da.tobytes() == db.tobytes()
    assert ra.tobytes() != rc.tobytes()


def test_indoor_room_depth_range_and_no_holes() -> None:
    scene = Scene.sample(np.random.default_rng(2), "indoor", texture_size=64)
    names = scene.surface_names
    assert {"floor", "ceiling", "wall+x", "wall-x", "wall+y", "wall-y"} <= set(names)
    _, depth = render_views(scene, pinhole_K(64, 48, 30.0), _views())
    assert np.all(np.isfinite(depth))  # a closed room: every ray hits something
    assert 0.3 * 0.7 <= depth.min() and depth.max() < 10.0


def test_outdoor_has_open_sky_and_far_depths() -> None:
    scene = Scene.sample(np.random.default_rng(2), "outdoor", texture_size=64)
    assert "ceiling" not in scene.surface_names
    _, depth = render_views(scene, pinhole_K(64, 48, 40.0), _views(1.6))
    assert np.isnan(depth).mean() > 0.05  # sky
    assert np.nanmax(depth) > 20.0 and np.nanmax(depth) < 80.0
    assert np.nanmin(depth) >= 1.0 * 0.7


def _rect_distance(p_3: np.ndarray, r) -> float:
    d = p_3 - np.asarray(r.center_3)
    u, v = np.asarray(r.u_3), np.asarray(r.v_3)
    a, b, n = d @ u, d @ v, d @ np.cross(u, v)
    return float(np.sqrt(max(abs(a) - r.half_u, 0) ** 2 + max(abs(b) - r.half_v, 0) ** 2 + n * n))


WALLS = ("floor", "ceiling", "wall+x", "wall-x", "wall+y", "wall-y")


def test_room_scale_moves_only_the_walls_out_from_the_walkable_region() -> None:
    """The walls' distance beyond the walkable region scales; every object stays where factor 1 puts it."""
    (wx, wy, _), f = PROFILES[DepthProfile.INDOOR].walk_half_3, 1.5
    plain = Scene.sample(np.random.default_rng(3), "indoor", texture_size=32)
    far = Scene.sample(np.random.default_rng(3), "indoor", texture_size=32, room_scale=f)
    walls = {r.name: r for r in plain.rects if r.name in WALLS}
    far_walls = {r.name: r for r in far.rects if r.name in WALLS}
    for name, axis, half in (("wall+x", 0, wx), ("wall-x", 0, -wx), ("wall+y", 1, wy), ("wall-y", 1, -wy)):
        gap, far_gap = walls[name].center_3[axis] - half, far_walls[name].center_3[axis] - half
        assert far_gap == pytest.approx(f * gap, rel=1e-9) and abs(gap) > 1.0
    assert far_walls["floor"].center_3[2] == 0.0 and far_walls["ceiling"].center_3[2] == walls["ceiling"].center_3[2]
    assert [r for r in plain.rects if r.name not in WALLS] == [r for r in far.rects if r.name not in WALLS]
    assert plain.spheres == far.spheres and len(plain.rects) > 6
    with pytest.raises(DataError, match="room_scale"):
        Scene.sample(np.random.default_rng(3), "outdoor", texture_size=32, room_scale=f)


def test_objects_keep_clear_of_the_camera_path() -> None:
    path = np.stack([np.linspace(-1.5, 1.5, 40), 0.3 * np.sin(np.linspace(0, 6, 40)), np.full(40, 1.4)], axis=1)
    scene = Scene.sample(np.random.default_rng(8), "indoor", keep_out_n3=path, n_objects=25, texture_size=64)
    walls = {"floor", "ceiling", "wall+x", "wall-x", "wall+y", "wall-y"}
    objects = [r for r in scene.rects if r.name not in walls]
    assert len(objects) + len(scene.spheres) >= 10
    clearance = 0.3 / 0.7
    for r in objects:
        assert min(_rect_distance(p, r) for p in path) >= clearance - 1e-9, r.name
    for s in scene.spheres:
        assert np.min(np.linalg.norm(path - s.center_3, axis=1)) - s.radius >= clearance - 1e-9


def test_camera_path_outside_the_room_is_an_error() -> None:
    with pytest.raises(DataError, match="keep_out_n3"):
        Scene.sample(np.random.default_rng(0), "indoor", keep_out_n3=np.array([[20.0, 0.0, 1.4]]), texture_size=32)


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"min_depth": 2.0, "max_depth": 2.0}, "depth range"),
        ({"min_depth": -1.0}, "depth range"),
        ({"low_texture_fraction": 1.5}, "low_texture_fraction"),
        ({"n_objects": -2}, "n_objects"),
        ({"room_scale": 0.8}, "room_scale"),
        ({"room_scale": float("nan")}, "room_scale"),
    ],
)
def test_bad_scene_parameters_are_clear_errors(kwargs: dict, field: str) -> None:
    with pytest.raises(DataError, match=field):
        Scene.sample(np.random.default_rng(0), "indoor", texture_size=32, **kwargs)
    with pytest.raises(DataError, match="profile"):
        Scene.sample(np.random.default_rng(0), "underwater")


@pytest.mark.parametrize("kind", list(TextureKind))
def test_textures_are_periodic_tiles_with_multiscale_detail(kind: TextureKind) -> None:
    tile = make_texture(kind, np.random.default_rng(1), 128)
    assert tile.shape == (128, 128, 3) and tile.dtype == np.float32
    assert 0.0 <= tile.min() and tile.max() <= 1.0
    gray = tile.mean(-1) * 255.0
    # periodic: the seam (last row/column next to the first) is no rougher than the interior
    seam = np.mean((gray[0] - gray[-1]) ** 2) + np.mean((gray[:, 0] - gray[:, -1]) ** 2)
    interior = np.mean(np.diff(gray, axis=0) ** 2) + np.mean(np.diff(gray, axis=1) ** 2)
    assert seam <= 3.0 * interior + 1e-3
    if kind is TextureKind.LOW:
        assert np.ptp(gray) < 0.02 * 255
    else:  # detail at several scales: contrast survives 4x and 16x box down-sampling
        for factor in (1, 4, 16):
            coarse = gray.reshape(128 // factor, factor, 128 // factor, factor).mean((1, 3))
            assert coarse.std() > 3.0, factor


def test_low_texture_plane_is_measurably_low_texture() -> None:
    K = pinhole_K(96, 72, 90.0)
    energies = {}
    for kind in TextureKind:
        rgb, _ = render_views(fronto_parallel_plane_scene(2.0, kind, seed=1), K, np.eye(4)[None])
        energies[kind] = gradient_energy(rgb[0].astype(np.float64).mean(-1))
    assert energies[TextureKind.LOW] < LOW_ENERGY_DN2
    for kind in TEXTURED_KINDS:
        assert energies[kind] > TEXTURED_ENERGY_DN2, kind


def test_low_texture_fraction_and_with_low_texture() -> None:
    none = Scene.sample(np.random.default_rng(3), "indoor", low_texture_fraction=0.0, texture_size=64)
    every = Scene.sample(np.random.default_rng(3), "indoor", low_texture_fraction=1.0, texture_size=64)
    assert not any(m.low_texture for m in none.materials)
    assert all(m.low_texture for m in every.materials)
    edited = none.with_low_texture(["floor", "wall+x"])
    ids = [edited.surface_names.index(n) for n in ("floor", "wall+x")]
    K = pinhole_K(96, 72, 60.0)
    looking_down_x = camera_poses(np.array([[0.0, 0.0, 1.4]]), np.zeros(1), np.array([0.35]), np.zeros(1))[0]
    for scene, expect_low in ((none, False), (edited, True)):
        hits = raycast(scene, K, looking_down_x, 72, 96)
        gray = np.rint(shade(scene, hits) * 255.0).mean(-1)
        for sid in ids:
            mask = hits.surface_hw == sid
            assert mask.sum() > 200
            assert scene.low_texture_mask(hits.surface_hw)[mask].all() == expect_low
            energy = gradient_energy(gray, mask)
            assert (energy < LOW_ENERGY_DN2) == expect_low, (scene.surface_names[sid], energy)
    with pytest.raises(DataError, match="surface"):
        none.with_low_texture(["no-such-wall"])
