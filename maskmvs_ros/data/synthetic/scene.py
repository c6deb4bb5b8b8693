"""Analytic scenes: textured rectangles and spheres, and procedural sampling.

World frame (all synthetic data): right-handed, metres, **z up**, origin on
the floor (ground) at the centre of the walkable region; x is the room's long
axis. Cameras use the optical convention (x right, y down, z forward).

A scene is a list of rectangles (walls, floor, ceiling, box faces, slanted
planes) and spheres, each with a material: a texture tile from the scene's
bank, a metric texture density (texels per metre), a UV offset and an RGB
tint. Texture coordinates are metric surface coordinates, so a surface point
has one colour whatever the view.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from maskmvs_ros.data.synthetic.photos import photo_tile
from maskmvs_ros.data.synthetic.textures import TEXTURED_KINDS, TextureKind, make_texture
from maskmvs_ros.errors import DataError

__all__ = [
    "DepthProfile",
    "ProfileSpec",
    "PROFILES",
    "Material",
    "Rect",
    "Sphere",
    "Scene",
    "rect_facing",
    "fronto_parallel_plane_scene",
]


class DepthProfile(str, Enum):
    """Scene families with their depth ranges."""

    INDOOR = "indoor"  # closed room, about 0.3 - 10 m
    OUTDOOR = "outdoor"  # open ground, buildings, sky; about 1 - 80 m


@dataclass(frozen=True)
class ProfileSpec:
    """Layout constants of a profile (metres, world frame).

    ``walk_half_3`` bounds the region around the world origin at height
    ``eye_height`` in which every built-in trajectory stays; sampled objects
    keep ``min_depth / 0.7`` away from the camera path and walls stay beyond
    the walkable region, so GT depth is at least about ``min_depth`` for
    diagonal fields of view up to about 90 degrees.
    """

    min_depth: float
    max_depth: float
    eye_height: float
    walk_half_3: tuple[float, float, float]
    n_objects: tuple[int, int]
    object_scale: float
    base_density: float  # texels per metre near the camera


PROFILES: dict[DepthProfile, ProfileSpec] = {
    DepthProfile.INDOOR: ProfileSpec(0.3, 10.0, 1.4, (1.6, 1.1, 0.35), (8, 18), 1.0, 100.0),
    DepthProfile.OUTDOOR: ProfileSpec(1.0, 80.0, 1.6, (6.0, 4.0, 0.3), (12, 24), 3.0, 60.0),
}


@dataclass(frozen=True)
class Material:
    """Appearance of one surface: tile ``texture`` sampled at ``density`` texels/m."""

    texture: int
    density: float
    offset_uv: tuple[float, float] = (0.0, 0.0)  # texels
    tint_3: tuple[float, float, float] = (1.0, 1.0, 1.0)
    low_texture: bool = False


@dataclass(frozen=True)
class Rect:
    """Planar rectangle ``center + a u + b v``, ``|a| <= half_u``, ``|b| <= half_v`` (m).

    ``u_3`` and ``v_3`` are orthonormal; the normal is ``u x v``. A one-sided
    rectangle (a box face, a wall) is only visible from its normal side.
    """

    name: str
    center_3: tuple[float, float, float]
    u_3: tuple[float, float, float]
    v_3: tuple[float, float, float]
    half_u: float
    half_v: float
    material: int
    one_sided: bool = False


@dataclass(frozen=True)
class Sphere:
    """Sphere of ``radius`` (m) at ``center_3`` (world)."""

    name: str
    center_3: tuple[float, float, float]
    radius: float
    material: int


def _vec3(v: Any) -> tuple[float, float, float]:
    x, y, z = map(float, v)
    return (x, y, z)


def rect_facing(
    name: str,
    center_3,
    normal_3,
    half_u: float,
    half_v: float,
    material: int,
    one_sided: bool = False,
    up_3=(0.0, 0.0, 1.0),
) -> Rect:
    """Rectangle at ``center_3`` whose normal is ``normal_3``; ``v`` is as close to ``-up`` as possible."""
    n = np.asarray(normal_3, dtype=np.float64)
    n = n / np.linalg.norm(n)
    up = np.asarray(up_3, dtype=np.float64)
    u = np.cross(up, n)
    if np.linalg.norm(u) < 1e-6:  # normal parallel to up: pick any horizontal u
        u = np.cross((1.0, 0.0, 0.0), n) if abs(n[0]) < 0.9 else np.cross((0.0, 1.0, 0.0), n)
    u = u / np.linalg.norm(u)
    v = np.cross(n, u)
    return Rect(
        name,
        _vec3(center_3),
        _vec3(u),
        _vec3(v),
        float(half_u),
        float(half_v),
        int(material),
        one_sided,
    )


def _box_faces(name: str, center_3, R_33: np.ndarray, half_3, materials: list[int]) -> list[Rect]:
    """Six outward-facing one-sided rectangles of an oriented box."""
    c = np.asarray(center_3, dtype=np.float64)
    h = np.asarray(half_3, dtype=np.float64)
    faces: list[Rect] = []
    for axis in range(3):
        a1, a2 = (axis + 1) % 3, (axis + 2) % 3  # right-handed: e_a1 x e_a2 = e_axis
        for sign in (1.0, -1.0):
            u = R_33[:, a1] * sign
            v = R_33[:, a2]
            fc = c + sign * h[axis] * R_33[:, axis]
            faces.append(
                Rect(
                    f"{name}.{'+-'[sign < 0]}{'xyz'[axis]}",
                    tuple(fc),
                    tuple(u),
                    tuple(v),
                    float(h[a1]),
                    float(h[a2]),
                    materials[len(faces)],
                    True,
                )
            )
    return faces


@dataclass(frozen=True, eq=False)
class Scene:
    """An analytic scene plus its texture bank.

    Attributes:
        rects, spheres: the primitives; surface id ``i < len(rects)`` is a
            rectangle, ``len(rects) + j`` is sphere ``j``.
        materials: per-surface appearance records.
        textures: float32 (S, S, 3) periodic albedo tiles.
        profile, min_depth, max_depth: depth range (m); hits beyond
            ``max_depth`` count as sky.
        light_3: unit direction towards the light (world), fixed per scene.
        ambient: ambient shading term in [0, 1].
        sky_rgb: colour of rays that hit nothing, in [0, 1].
    """

    rects: tuple[Rect, ...]
    spheres: tuple[Sphere, ...]
    materials: tuple[Material, ...]
    textures: tuple[np.ndarray, ...]
    profile: DepthProfile = DepthProfile.INDOOR
    min_depth: float = 0.3
    max_depth: float = 10.0
    light_3: tuple[float, float, float] = (0.38, 0.23, 0.9)
    ambient: float = 0.45
    sky_rgb: tuple[float, float, float] = (0.55, 0.7, 0.92)
    tables: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        shapes = sorted({t.shape for t in self.textures})
        if len(shapes) != 1 or len(shapes[0]) != 3 or shapes[0][2] != 3 or shapes[0][0] != shapes[0][1]:
            raise DataError(f"textures: expected equal square (S, S, 3) tiles, got shapes {shapes}")
        object.__setattr__(self, "tables", self._build_tables())

    # ----- derived arrays used by the renderer --------------------------------------------
    @property
    def n_surfaces(self) -> int:
        """Number of surfaces (rectangles + spheres)."""
        return len(self.rects) + len(self.spheres)

    @property
    def surface_names(self) -> list[str]:
        """Names of all surfaces in id order."""
        return [r.name for r in self.rects] + [s.name for s in self.spheres]

    def _build_tables(self) -> dict:
        size = self.textures[0].shape[0]
        tiles = [np.concatenate([t, t[:1]], axis=0) for t in self.textures]  # wrap row for bilinear
        tiles = [np.concatenate([t, t[:, :1]], axis=1) for t in tiles]  # wrap column
        light = np.asarray(self.light_3, dtype=np.float64)
        light /= np.linalg.norm(light)
        n_rect = len(self.rects)
        rc = np.array([r.center_3 for r in self.rects], dtype=np.float64).reshape(n_rect, 3)
        ru = np.array([r.u_3 for r in self.rects], dtype=np.float64).reshape(n_rect, 3)
        rv = np.array([r.v_3 for r in self.rects], dtype=np.float64).reshape(n_rect, 3)
        rn = np.cross(ru, rv).reshape(n_rect, 3)
        ndl = rn @ light
        one_sided = np.array([r.one_sided for r in self.rects], dtype=bool)
        diffuse = np.where(one_sided, np.maximum(ndl, 0.0), np.abs(ndl))
        shade = np.concatenate([self.ambient + (1.0 - self.ambient) * diffuse, np.ones(len(self.spheres))])
        prims: list[Rect | Sphere] = [*self.rects, *self.spheres]
        mats = [self.materials[s.material] for s in prims]
        tint = np.array([m.tint_3 for m in mats], dtype=np.float64).reshape(-1, 3)
        # one extra row (index n_surfaces) for "no hit": zero factor, so sky is added separately
        factor = np.concatenate([tint * shade[:, None], np.zeros((1, 3))]).astype(np.float32)

        def pad(a: Any, v: float) -> np.ndarray:
            return np.concatenate([np.asarray(a, np.float32).reshape(-1), [v]]).astype(np.float32)

        return {
            "tex_size": size,
            "atlas": np.ascontiguousarray(np.concatenate(tiles, axis=0)),
            "rect_c": rc,
            "rect_u": ru,
            "rect_v": rv,
            "rect_n": rn,
            "rect_half": np.array([(r.half_u, r.half_v) for r in self.rects], dtype=np.float64).reshape(n_rect, 2),
            "rect_one_sided": one_sided,
            "sph_c": np.array([s.center_3 for s in self.spheres], dtype=np.float64).reshape(-1, 3),
            "sph_r": np.array([s.radius for s in self.spheres], dtype=np.float64),
            "factor": factor,
            "density": pad([m.density for m in mats], 0.0),
            "off_u": pad([m.offset_uv[0] for m in mats], 0.0),
            "off_v": pad([m.offset_uv[1] for m in mats], 0.0),
            "row0": pad([m.texture * (size + 1) for m in mats], 0.0),
            "low_texture": np.array([m.low_texture for m in mats] + [False], dtype=bool),
            "light": light,
        }

    def low_texture_mask(self, surface_hw: np.ndarray) -> np.ndarray:
        """Boolean (H, W): pixels whose surface id (from :func:`raycast`) is low-texture."""
        return self.tables["low_texture"][surface_hw]

    # ----- edits -------------------------------------------------------------------------
    def with_low_texture(self, surfaces: Iterable[int | str]) -> Scene:
        """Copy of the scene where the given surfaces (ids or names) are low-texture.

        Each named surface gets its own material that uses the scene's ``LOW``
        tile (added if missing), keeping its tint.
        """
        names = self.surface_names
        ids = set()
        for s in surfaces:
            if isinstance(s, str):
                if s not in names:
                    raise DataError(f"surface: unknown surface name {s!r}; known: {names}")
                ids.add(names.index(s))
            elif 0 <= int(s) < self.n_surfaces:
                ids.add(int(s))
            else:
                raise DataError(f"surface: id {s} out of range [0, {self.n_surfaces})")
        textures = list(self.textures)
        low_tile = next((i for i, m in enumerate(self.materials) if m.low_texture), None)
        low_tile = self.materials[low_tile].texture if low_tile is not None else None
        if low_tile is None:
            size = textures[0].shape[0]
            textures.append(np.full((size, size, 3), 0.6, dtype=np.float32))
            low_tile = len(textures) - 1
        materials = list(self.materials)
        rects, spheres = list(self.rects), list(self.spheres)
        for i in sorted(ids):
            prim = rects[i] if i < len(rects) else spheres[i - len(rects)]
            old = materials[prim.material]
            materials.append(dataclasses.replace(old, texture=low_tile, low_texture=True))
            if isinstance(prim, Rect):
                rects[i] = dataclasses.replace(prim, material=len(materials) - 1)
            else:
                spheres[i - len(rects)] = dataclasses.replace(prim, material=len(materials) - 1)
        return dataclasses.replace(
            self, rects=tuple(rects), spheres=tuple(spheres), materials=tuple(materials), textures=tuple(textures)
        )

    # ----- sampling ----------------------------------------------------------------------
    @classmethod
    def sample(
        cls,
        rng: np.random.Generator,
        profile: DepthProfile | str = DepthProfile.INDOOR,
        *,
        keep_out_n3: np.ndarray | None = None,
        low_texture_fraction: float = 0.2,
        n_objects: int | None = None,
        min_depth: float | None = None,
        max_depth: float | None = None,
        texture_size: int = 256,
        photos: tuple = (),
        photo_fraction: float = 0.0,
        room_scale: float = 1.0,
    ) -> Scene:
        """Sample a procedural scene; the same generator state gives the same scene bit for bit.

        Args:
            rng: random source.
            profile: ``indoor`` (a room with floor, ceiling, four walls) or
                ``outdoor`` (ground, a ring of buildings, open sky).
            keep_out_n3: camera positions (world, m) that objects must keep
                ``min_depth / 0.7`` away from; default: the profile's whole
                walkable region.
            low_texture_fraction: probability that a wall / object is low-texture.
            n_objects: number of boxes, spheres and slanted planes (default random).
            min_depth: nearest depth in m (default: the profile's).
            max_depth: farthest depth in m (default: the profile's, times ``room_scale``).
            texture_size: texture tile side in texels.
            photos: photograph paths for photo tiles (:mod:`maskmvs_ros.data.synthetic.photos`).
            photo_fraction: probability that a textured surface wears a photo tile.
            room_scale: ``indoor`` only: the walls' distance beyond the walkable region times this factor
                (>= 1; the objects stay inside the room of factor 1), for rooms with far walls. The floor's,
                ceiling's and walls' texel density follows the room's larger half-extent, as at factor 1, so
                their texture is coarser in a larger room.
        """
        try:
            profile = DepthProfile(profile)
        except ValueError as err:
            raise DataError(
                f"profile: unknown profile {profile!r}; choose one of {[p.value for p in DepthProfile]}"
            ) from err
        return _SceneSampler(
            rng, profile, low_texture_fraction, min_depth, max_depth, texture_size, photos, photo_fraction, room_scale
        ).sample(keep_out_n3, n_objects)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform random rotation matrix (from a random unit quaternion)."""
    w, x, y, z = rng.standard_normal(4)
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _yaw(angle_rad: float) -> np.ndarray:
    """Rotation about world z by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rect_distance(P_n3: np.ndarray, r: Rect) -> np.ndarray:
    """Euclidean distance (m) from points to a rectangle."""
    d = P_n3 - np.asarray(r.center_3)
    u, v = np.asarray(r.u_3), np.asarray(r.v_3)
    a = np.maximum(np.abs(d @ u) - r.half_u, 0.0)
    b = np.maximum(np.abs(d @ v) - r.half_v, 0.0)
    c = d @ np.cross(u, v)
    return np.sqrt(a * a + b * b + c * c)


def _box_distance(P_n3: np.ndarray, c_3: np.ndarray, R_33: np.ndarray, half_3: np.ndarray) -> np.ndarray:
    """Euclidean distance (m) from points to a solid oriented box (0 inside)."""
    q = np.maximum(np.abs((P_n3 - c_3) @ R_33) - half_3, 0.0)
    return np.linalg.norm(q, axis=1)


class _SceneSampler:
    """Draws one procedural scene; every random draw goes through ``rng`` in a fixed order."""

    PHOTO_TILES = 8  # photo tiles in a scene's bank when photographs are given

    def __init__(
        self,
        rng,
        profile,
        low_fraction,
        min_depth,
        max_depth,
        texture_size,
        photos=(),
        photo_fraction=0.0,
        room_scale=1.0,
    ) -> None:
        spec = PROFILES[profile]
        self.rng, self.profile, self.spec = rng, profile, spec
        indoor = profile is DepthProfile.INDOOR
        if not _is_factor(room_scale) or not room_scale >= 1.0 or (room_scale != 1.0 and not indoor):
            raise DataError(f"room_scale: a factor >= 1 for indoor rooms, got {room_scale!r} for {profile.value}")
        self.room_scale = float(room_scale)
        self.min_depth = spec.min_depth if min_depth is None else float(min_depth)
        self.max_depth = spec.max_depth * self.room_scale if max_depth is None else float(max_depth)
        if not (0.0 < self.min_depth < self.max_depth) or not np.isfinite(self.max_depth):
            raise DataError(
                f"depth range: need 0 < min_depth < max_depth, got min_depth={self.min_depth}, "
                f"max_depth={self.max_depth}"
            )
        if not 0.0 <= float(low_fraction) <= 1.0:
            raise DataError(f"low_texture_fraction: must be in [0, 1], got {low_fraction}")
        if int(texture_size) < 16:
            raise DataError(f"texture_size: must be >= 16 texels, got {texture_size}")
        self.low_fraction = float(low_fraction)
        self.size = int(texture_size)
        self.clearance = self.min_depth / 0.7
        if not 0.0 <= float(photo_fraction) <= 1.0 or (photo_fraction > 0 and not photos):
            raise DataError(
                f"photo_fraction: must be in [0, 1] and needs photographs, got {photo_fraction} "
                f"with {len(photos)} photographs"
            )
        self.photo_fraction = float(photo_fraction)
        self.textures = [make_texture(k, rng, self.size) for k in (*TEXTURED_KINDS, *TEXTURED_KINDS)]
        self.n_procedural = len(self.textures)
        if self.photo_fraction > 0:
            picks = rng.integers(len(photos), size=self.PHOTO_TILES)
            self.textures += [photo_tile(photos[int(i)], rng, self.size) for i in picks]
        self.n_textured = len(self.textures)
        self.textures.append(make_texture(TextureKind.LOW, rng, self.size))
        self.materials: list[Material] = []
        self.rects: list[Rect] = []
        self.spheres: list[Sphere] = []

    def _material(self, low: bool, distance_m: float, tint=None, texture=None) -> int:
        """Append a material; density falls off with distance so texels stay near pixel size."""
        rng = self.rng
        if low:
            tex = self.n_textured
        elif texture is not None:
            tex = texture
        elif self.photo_fraction > 0 and rng.random() < self.photo_fraction:
            tex = self.n_procedural + int(rng.integers(self.n_textured - self.n_procedural))
        else:
            tex = int(rng.integers(self.n_procedural))
        ref = 3.0 * self.spec.object_scale
        density = self.spec.base_density * rng.uniform(0.8, 1.25) * min(1.0, ref / max(distance_m, 1e-3))
        offset = tuple(rng.uniform(0.0, self.size, 2))
        if tint is None:  # low-texture surfaces share one flat tile: give each its own colour
            tint = tuple(rng.uniform(0.35, 1.5, 3) if low else rng.uniform(0.75, 1.15, 3))
        self.materials.append(Material(tex, float(density), offset, tint, low))
        return len(self.materials) - 1

    def _low(self) -> bool:
        return bool(self.rng.random() < self.low_fraction)

    def _add_box(self, name, c_3, R_33, half_3, low: bool) -> None:
        dist = float(np.linalg.norm(c_3 - np.array([0.0, 0.0, self.spec.eye_height])))
        first = self._material(low, dist)
        mats = [first] + [
            self._material(low, dist, self.materials[first].tint_3, self.materials[first].texture) for _ in range(5)
        ]
        self.rects.extend(_box_faces(name, c_3, R_33, half_3, mats))

    def _room(self) -> tuple[np.ndarray, np.ndarray]:
        """Indoor: floor, ceiling and four inward-facing walls; returns the objects' room (lo_3, hi_3)."""
        rng, (wx, wy, _) = self.rng, self.spec.walk_half_3
        # 5.4-9.2 m x 4.2-6.6 m x 2.5-3.2 m: every wall point is within ~8 m of the walkable region (room_scale 1)
        hx, hy, hz = rng.uniform(wx + 1.1, wx + 3.0), rng.uniform(wy + 1.0, wy + 2.2), rng.uniform(2.5, 3.2)
        cx, cy = rng.uniform(-0.3, 0.3) * (hx - wx - 1.1), rng.uniform(-0.3, 0.3) * (hy - wy - 1.0)
        inner = np.array([cx - hx, cy - hy, 0.0]), np.array([cx + hx, cy + hy, hz])  # where the objects go
        if self.room_scale != 1.0:  # the walls' distance beyond the walkable region (|x| <= wx, |y| <= wy), scaled
            f = self.room_scale
            wall_lo = np.array([-wx - f * (hx - cx - wx), -wy - f * (hy - cy - wy)])
            wall_hi = np.array([wx + f * (cx + hx - wx), wy + f * (cy + hy - wy)])
            (cx, cy), (hx, hy) = (wall_lo + wall_hi) / 2, (wall_hi - wall_lo) / 2
        e = 0.01  # overlap at the corners so no ray slips between two walls
        X, Y = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
        nX, nY, nZ = (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)
        walls = [
            ("floor", (cx, cy, 0.0), X, Y, hx, hy),
            ("ceiling", (cx, cy, hz), Y, X, hy, hx),
            ("wall+x", (cx + hx, cy, hz / 2), Y, nZ, hy, hz / 2),
            ("wall-x", (cx - hx, cy, hz / 2), nY, nZ, hy, hz / 2),
            ("wall+y", (cx, cy + hy, hz / 2), nX, nZ, hx, hz / 2),
            ("wall-y", (cx, cy - hy, hz / 2), X, nZ, hx, hz / 2),
        ]
        for name, c, u, v, a, b in walls:
            mat = self._material(self._low(), max(hx, hy))
            self.rects.append(Rect(name, c, u, v, a + e, b + e, mat, True))
        return inner

    def _outdoor(self) -> tuple[np.ndarray, np.ndarray]:
        """Outdoor: a 100 m ground square and a ring of buildings; open sky above."""
        rng = self.rng
        ground = 50.0
        mat = self._material(self._low(), 8.0)
        self.rects.append(Rect("ground", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), ground, ground, mat, True))
        n_build = int(rng.integers(8, 15))
        for i in range(n_build):
            angle = 2.0 * np.pi * (i + rng.uniform(-0.3, 0.3)) / n_build
            radius = rng.uniform(26.0, 40.0)
            half = np.array([rng.uniform(3.0, 7.0), rng.uniform(3.0, 8.0), rng.uniform(2.5, 12.5)])
            c = np.array([radius * np.cos(angle), radius * np.sin(angle), half[2]])
            self._add_box(f"building{i}", c, _yaw(angle + rng.uniform(-0.3, 0.3)), half, self._low())
        return np.array([-ground, -ground, 0.0]), np.array([ground, ground, 60.0])

    def _keep_out_grid(self) -> tuple[np.ndarray, float]:
        """Points filling the walkable region, and the extra clearance their spacing needs."""
        wx, wy, wz = self.spec.walk_half_3
        step = 0.25 * self.spec.object_scale
        axes = [np.linspace(-w, w, max(2, int(np.ceil(2 * w / step)) + 1)) for w in (wx, wy, wz)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        grid[:, 2] += self.spec.eye_height
        return grid, 0.5 * step * np.sqrt(3.0)

    def _try_object(self, index: int, lo_3, hi_3, P_n3, clearance) -> bool:
        """Draw one object; keep it if it clears the camera path and stays in bounds."""
        rng, s = self.rng, self.spec.object_scale
        kind = rng.choice(3, p=(0.45, 0.25, 0.30))
        on_floor = rng.random() < 0.6
        if self.profile is DepthProfile.INDOOR:
            xy = rng.uniform(lo_3[:2] + 0.1, hi_3[:2] - 0.1)
        else:
            r, a = rng.uniform(self.spec.walk_half_3[0] * 0.3, 22.0), rng.uniform(0.0, 2.0 * np.pi)
            xy = np.array([r * np.cos(a), r * np.sin(a)])
        top = min(hi_3[2], 3.0 * s)
        low = self._low()
        if kind == 0:  # box
            half = rng.uniform(0.12, 0.6, 3) * s
            R = _yaw(rng.uniform(0.0, 2.0 * np.pi)) if on_floor else _random_rotation(rng)
            ext = np.abs(R) @ half
            z = ext[2] if on_floor else rng.uniform(0.2 + ext[2], max(top - 0.2 - ext[2], 0.3 + ext[2]))
            c = np.array([xy[0], xy[1], z])
            dist = _box_distance(P_n3, c, R, half)
            if dist.min() < clearance or np.any(c - ext < lo_3 - 1e-9) or np.any(c + ext > hi_3):
                return False
            self._add_box(f"box{index}", c, R, half, low)
        elif kind == 1:  # sphere
            radius = rng.uniform(0.1, 0.45) * s
            z = radius if on_floor else rng.uniform(0.2 + radius, max(top - 0.2 - radius, 0.3 + radius))
            c = np.array([xy[0], xy[1], z])
            dist = np.linalg.norm(P_n3 - c, axis=1) - radius
            if dist.min() < clearance or np.any(c - radius < lo_3 - 1e-9) or np.any(c + radius > hi_3):
                return False
            mat = self._material(low, float(np.linalg.norm(c - (0, 0, self.spec.eye_height))))
            self.spheres.append(Sphere(f"sphere{index}", tuple(c), float(radius), mat))
        else:  # slanted plane
            hu, hv = rng.uniform(0.25, 0.9, 2) * s
            normal = rng.standard_normal(3)
            rect = rect_facing(f"plane{index}", (0.0, 0.0, 0.0), normal, hu, hv, -1)
            ext = np.abs(np.array(rect.u_3)) * hu + np.abs(np.array(rect.v_3)) * hv
            z = ext[2] if on_floor else rng.uniform(0.2 + ext[2], max(top - 0.2 - ext[2], 0.3 + ext[2]))
            c = np.array([xy[0], xy[1], z])
            rect = dataclasses.replace(rect, center_3=tuple(c))
            if _rect_distance(P_n3, rect).min() < clearance or np.any(c - ext < lo_3 - 1e-9) or np.any(c + ext > hi_3):
                return False
            mat = self._material(low, float(np.linalg.norm(c - (0, 0, self.spec.eye_height))))
            self.rects.append(dataclasses.replace(rect, material=mat))
        return True

    def sample(self, keep_out_n3: np.ndarray | None, n_objects: int | None) -> Scene:
        lo, hi = self._room() if self.profile is DepthProfile.INDOOR else self._outdoor()
        if keep_out_n3 is None:
            P, extra = self._keep_out_grid()
        else:
            P, extra = np.asarray(keep_out_n3, dtype=np.float64).reshape(-1, 3), 0.0
            P = P[np.all(np.isfinite(P), axis=1)]
            margin = self.min_depth
            if P.size and (np.any(P.min(0) < lo + margin) or np.any(P.max(0) > hi - margin)):
                raise DataError(
                    f"keep_out_n3: camera path spans {P.min(0).round(2).tolist()} .. "
                    f"{P.max(0).round(2).tolist()} m, outside the scene bounds "
                    f"{lo.round(2).tolist()} .. {hi.round(2).tolist()} m less {margin:.2f} m"
                )
        if n_objects is None:
            n_objects = int(self.rng.integers(self.spec.n_objects[0], self.spec.n_objects[1] + 1))
        elif int(n_objects) < 0:
            raise DataError(f"n_objects: must be >= 0, got {n_objects}")
        for i in range(int(n_objects)):
            for _ in range(40):
                if self._try_object(i, lo, hi, P, self.clearance + extra):
                    break
        return Scene(
            tuple(self.rects),
            tuple(self.spheres),
            tuple(self.materials),
            tuple(self.textures),
            profile=self.profile,
            min_depth=self.min_depth,
            max_depth=self.max_depth,
            light_3=tuple(_unit3(self.rng.uniform((-0.5, -0.5, 0.7), (0.5, 0.5, 1.0)))),
        )


def _is_factor(x: object) -> bool:
    """Whether ``x`` is a finite real number (not a bool)."""
    return isinstance(x, (int, float, np.floating, np.integer)) and not isinstance(x, bool) and bool(np.isfinite(x))


def _unit3(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=np.float64) / np.linalg.norm(v)


def fronto_parallel_plane_scene(
    depth_m: float,
    texture: TextureKind | str = TextureKind.NOISE,
    *,
    world_T_cam: np.ndarray | None = None,
    seed: int = 0,
    half_size_m: float | None = None,
    density: float | None = None,
    texture_size: int = 256,
) -> Scene:
    """A single textured plane perpendicular to a camera's optical axis at ``depth_m``.

    Args:
        depth_m: distance of the plane along the camera's optical axis (m).
        texture: texture family of the plane (``"low"`` for a low-texture plane).
        world_T_cam: the camera (default identity: the plane is ``z = depth_m``
            in the world); the plane's normal faces that camera.
        seed: seed of the texture.
        half_size_m: half extent (default ``20 * depth_m``: fills any
            reasonable view of cameras near ``world_T_cam``).
        density: texels per metre (default ``150 / depth_m``, about one texel
            per pixel at 150 px focal length).
        texture_size: texture tile side in texels.
    """
    if not np.isfinite(depth_m) or depth_m <= 0:
        raise DataError(f"depth_m: must be a positive finite distance in m, got {depth_m}")
    T = np.eye(4) if world_T_cam is None else np.asarray(world_T_cam, dtype=np.float64)
    rng = np.random.default_rng(seed)
    tile = make_texture(TextureKind(texture), rng, texture_size)
    kind = TextureKind(texture)
    mat = Material(0, float(density or 150.0 / depth_m), low_texture=kind is TextureKind.LOW)
    center = T[:3, 3] + depth_m * T[:3, 2]
    half = float(half_size_m or 20.0 * depth_m)
    # u = camera x, v = camera y, normal = x cross y = +z faces away; use -z facing the camera
    rect = Rect("plane", tuple(center), tuple(T[:3, 1]), tuple(T[:3, 0]), half, half, 0, True)
    return Scene((rect,), (), (mat,), (tile,), min_depth=0.05 * depth_m, max_depth=max(100.0, 10.0 * depth_m))
