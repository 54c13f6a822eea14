"""Procedural indoor scenes: rooms, furniture from primitives, windows, doors, glass.

A :class:`Scene` is one triangle mesh in a z-up world frame (metres) with a material per
triangle, point lights, and the 2D layout a trajectory planner needs (walkable floor
rectangles and the footprints of everything standing on the floor). Scenes are built by
seeded generators, one per family in :data:`SCENE_FAMILIES`; the same ``(family, seed,
config)`` always gives the same scene.

Materials carry a procedural colour texture (``pattern`` evaluated over a tileable
square of ``tile_m`` metres, see :func:`material_texture`) and the flags the sensor model
needs: ``specular`` (glossy surfaces, mirrors), ``dark`` (IR-absorbing) and
``transparent`` (glass).

Room sizes follow DESIGN.md §1.2: 3-15 m per side, 2.4-3.5 m high (halls up to 4.5 m),
so that in halls, corridors and large living rooms the far walls lie beyond the sensor's
6 m range.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

SCENE_FAMILIES = ("office", "living_room", "bedroom", "kitchen", "hall", "apartment")

# Side names of an axis-aligned room: the wall at y = y0 (south), y1 (north), x0 (west), x1 (east).
SIDES = ("S", "N", "W", "E")
DOOR_HEIGHT = 2.05


# --------------------------------------------------------------------------------------
# Data classes
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Material:
    """A surface material: colour texture plus the flags the depth sensor model reads.

    Attributes
    ----------
    name : str
        Unique within a scene.
    color, color2 : tuple of 3 float
        Primary and secondary albedo in sRGB, 0..1.
    pattern : str
        Texture pattern: ``plain``, ``noise``, ``checker``, ``tiles``, ``wood``,
        ``stripes``, ``marble``, ``brick``, ``books``, ``foliage``.
    pattern_scale : float
        Characteristic size of the pattern in metres (tile edge, plank width, stripe).
    specular, dark, transparent : bool
        Sensor-relevant flags: glossy, IR-absorbing, glass.
    shininess, specular_strength : float
        Blinn-Phong highlight exponent and weight (rendering only).
    reflectivity : float
        Mirror reflectance 0..1 (colour is blended with a one-bounce reflection).
    opacity : float
        For transparent materials, how much of the pane's own colour is seen (0..1).
    emissive : float
        Self-illumination added to the irradiance (sky, light fixtures).
    texture_seed : int
        Seed of the procedural texture.
    """

    name: str
    color: tuple[float, float, float]
    color2: tuple[float, float, float] | None = None
    pattern: str = "plain"
    pattern_scale: float = 0.5
    specular: bool = False
    dark: bool = False
    transparent: bool = False
    shininess: float = 40.0
    specular_strength: float = 0.0
    reflectivity: float = 0.0
    opacity: float = 1.0
    emissive: float = 0.0
    texture_seed: int = 0

    def to_dict(self) -> dict:
        """Plain-dictionary form (for ``meta.yaml``)."""
        d = {
            "name": self.name,
            "color": [round(float(c), 4) for c in self.color],
            "pattern": self.pattern,
            "pattern_scale": round(float(self.pattern_scale), 4),
            "specular": self.specular,
            "dark": self.dark,
            "transparent": self.transparent,
        }
        if self.color2 is not None:
            d["color2"] = [round(float(c), 4) for c in self.color2]
        for key in ("reflectivity", "emissive"):
            if getattr(self, key):
                d[key] = float(getattr(self, key))
        if self.transparent:
            d["opacity"] = float(self.opacity)
        return d


@dataclass(frozen=True)
class Light:
    """A point light (world frame, metres) with a scalar intensity and an RGB colour."""

    position: tuple[float, float, float]
    intensity: float = 1.0
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Obstacle:
    """The floor footprint of one primitive: a convex polygon and its height range.

    Attributes
    ----------
    polygon : ndarray, (K, 2) float64
        Convex footprint in world x, y (metres), counter-clockwise.
    z_min, z_max : float
        Vertical extent in metres.
    """

    polygon: np.ndarray
    z_min: float
    z_max: float


@dataclass(frozen=True)
class Room:
    """An axis-aligned room: ``rect = (x0, y0, x1, y1)`` on wall centre lines."""

    kind: str
    rect: tuple[float, float, float, float]
    height: float

    @property
    def size(self) -> tuple[float, float]:
        return (self.rect[2] - self.rect[0], self.rect[3] - self.rect[1])


@dataclass
class SceneConfig:
    """Settings shared by every scene family.

    Attributes
    ----------
    wall_thickness : float
        Thickness of interior walls in metres (each room builds half of it).
    furniture_density : float
        Multiplies the number of furniture pieces (0 gives empty rooms).
    window_probability : float
        Chance that an exterior wall side gets windows.
    mirror_probability, glass_probability : float
        Chance of mirrors and of glass pieces (glass tables, partitions, cabinets).
    cylinder_segments : int
        Facets of cylinders (columns, legs, lamps).
    backdrop : bool
        Surround the building by an outdoor backdrop (seen through windows).
    """

    wall_thickness: float = 0.12
    furniture_density: float = 1.0
    window_probability: float = 0.8
    mirror_probability: float = 0.5
    glass_probability: float = 0.5
    cylinder_segments: int = 24
    backdrop: bool = True


@dataclass
class Scene:
    """A procedural indoor scene.

    Attributes
    ----------
    family : str
    seed : int
    vertices : ndarray, (V, 3) float64
        World coordinates in metres, z up, floor at z = 0.
    faces : ndarray, (F, 3) int32
    face_material : ndarray, (F,) int32
        Index into ``materials`` per triangle.
    materials : list of Material
    lights : list of Light
    rooms : list of Room
    walkable : list of tuple
        Floor rectangles ``(x0, y0, x1, y1)`` a camera may move over (room interiors and
        door openings).
    obstacles : list of Obstacle
        Footprints of all primitives (walls and furniture).
    bounds : ndarray, (2, 3) float64
        Min and max corner of the building (without the outdoor backdrop).
    """

    family: str
    seed: int
    vertices: np.ndarray
    faces: np.ndarray
    face_material: np.ndarray
    materials: list[Material]
    lights: list[Light]
    rooms: list[Room]
    walkable: list[tuple[float, float, float, float]]
    obstacles: list[Obstacle]
    bounds: np.ndarray

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float64 unit face normals (world frame, from the winding)."""
        v = self.vertices
        f = self.faces
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.maximum(norm, 1e-12)

    def material_flags(self) -> np.ndarray:
        """(M, 3) bool array of ``(specular, dark, transparent)`` per material."""
        return np.array([[m.specular, m.dark, m.transparent] for m in self.materials], dtype=bool).reshape(-1, 3)

    def material_index(self, name: str) -> int:
        """Index of the material called ``name``."""
        for i, m in enumerate(self.materials):
            if m.name == name:
                return i
        raise KeyError(name)

    def summary(self) -> dict:
        """Plain-dictionary description for ``meta.yaml``."""
        return {
            "family": self.family,
            "seed": int(self.seed),
            "triangles": int(len(self.faces)),
            "bounds": [[round(float(x), 4) for x in row] for row in self.bounds],
            "rooms": [
                {"kind": r.kind, "rect": [round(float(x), 4) for x in r.rect], "height": round(float(r.height), 4)}
                for r in self.rooms
            ],
            "lights": [[round(float(x), 4) for x in light.position] for light in self.lights],
            "materials": [m.to_dict() for m in self.materials],
        }


# --------------------------------------------------------------------------------------
# Mesh building
# --------------------------------------------------------------------------------------

# Unit cube corners (index = x + 2y + 4z) and outward-wound triangles.
_CUBE_CORNERS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64) - 0.5
_CUBE_FACES = np.array(
    [[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
     [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]],
    dtype=np.int64,
)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class MeshBuilder:
    """Accumulates primitives (boxes, cylinders, quads) into one triangle mesh.

    Every primitive also records its floor footprint as an :class:`Obstacle` unless
    ``obstacle=False``.
    """

    def __init__(self, cylinder_segments: int = 24):
        self._verts: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._mats: list[np.ndarray] = []
        self._nv = 0
        self.materials: list[Material] = []
        self._mat_ids: dict[str, int] = {}
        self.obstacles: list[Obstacle] = []
        self.segments = int(cylinder_segments)

    def material(self, mat: Material) -> int:
        """Register ``mat`` (by name) and return its index."""
        if mat.name not in self._mat_ids:
            self._mat_ids[mat.name] = len(self.materials)
            self.materials.append(mat)
        return self._mat_ids[mat.name]

    def add(self, vertices: np.ndarray, faces: np.ndarray, mat: Material) -> None:
        """Append a raw triangle mesh with one material."""
        mid = self.material(mat)
        self._verts.append(np.asarray(vertices, dtype=np.float64))
        self._faces.append(np.asarray(faces, dtype=np.int64) + self._nv)
        self._mats.append(np.full(len(faces), mid, dtype=np.int32))
        self._nv += len(vertices)

    def box(self, center, size, mat: Material, yaw: float = 0.0, obstacle: bool = True) -> None:
        """An oriented box: ``center`` (3,), ``size`` (sx, sy, sz), rotated by ``yaw`` about z."""
        size = np.asarray(size, dtype=np.float64)
        if np.any(size <= 0):
            return
        R = _rot_z(yaw)
        v = (_CUBE_CORNERS * size) @ R.T + np.asarray(center, dtype=np.float64)
        self.add(v, _CUBE_FACES, mat)
        if obstacle:
            corners = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]) * size[:2]
            poly = corners @ R[:2, :2].T + np.asarray(center[:2], dtype=np.float64)
            self.obstacles.append(Obstacle(poly, center[2] - size[2] / 2, center[2] + size[2] / 2))

    def cylinder(self, base, radius: float, height: float, mat: Material, obstacle: bool = True,
                 segments: int | None = None) -> None:
        """A closed vertical cylinder standing on ``base`` (3,)."""
        n = int(segments or self.segments)
        a = np.arange(n) * (2 * math.pi / n)
        ring = np.stack([np.cos(a) * radius, np.sin(a) * radius], axis=1) + np.asarray(base[:2])
        z0, z1 = float(base[2]), float(base[2]) + height
        v = np.concatenate([
            np.column_stack([ring, np.full(n, z0)]),
            np.column_stack([ring, np.full(n, z1)]),
            [[base[0], base[1], z0], [base[0], base[1], z1]],
        ])
        i = np.arange(n)
        j = (i + 1) % n
        side = np.concatenate([np.stack([i, j, j + n], 1), np.stack([i, j + n, i + n], 1)])
        bottom = np.stack([np.full(n, 2 * n), j, i], 1)
        top = np.stack([np.full(n, 2 * n + 1), i + n, j + n], 1)
        self.add(v, np.concatenate([side, bottom, top]), mat)
        if obstacle:
            self.obstacles.append(Obstacle(ring.copy(), z0, z1))

    def quad(self, corners, mat: Material) -> None:
        """A planar quad from four corners (3,) in order; not an obstacle."""
        self.add(np.asarray(corners, dtype=np.float64), np.array([[0, 1, 2], [0, 2, 3]]), mat)

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(vertices (V,3) float64, faces (F,3) int32, face_material (F,) int32)``."""
        if not self._verts:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros(0, np.int32)
        return (
            np.concatenate(self._verts),
            np.concatenate(self._faces).astype(np.int32),
            np.concatenate(self._mats),
        )


class _Piece:
    """Places primitives in a furniture piece's local frame.

    Local frame: x along the width, y along the depth with the front facing +y, z up
    from the floor; the piece stands at world ``(x, y)`` rotated by ``yaw``.
    """

    def __init__(self, b: MeshBuilder, x: float, y: float, yaw: float, z0: float = 0.0):
        self.b = b
        self.origin = np.array([x, y])
        self.yaw = yaw
        self.R = _rot_z(yaw)[:2, :2]
        self.z0 = z0

    def _world(self, lx: float, ly: float) -> np.ndarray:
        return self.origin + self.R @ np.array([lx, ly])

    def box(self, lx, ly, z_bottom, sx, sy, sz, mat, obstacle=True) -> None:
        p = self._world(lx, ly)
        self.b.box((p[0], p[1], self.z0 + z_bottom + sz / 2), (sx, sy, sz), mat, yaw=self.yaw, obstacle=obstacle)

    def cyl(self, lx, ly, z_bottom, r, h, mat, obstacle=True, segments=None) -> None:
        p = self._world(lx, ly)
        self.b.cylinder((p[0], p[1], self.z0 + z_bottom), r, h, mat, obstacle=obstacle, segments=segments)


# --------------------------------------------------------------------------------------
# Materials
# --------------------------------------------------------------------------------------


class Palette:
    """Seeded material factory; every material it makes gets a unique name."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self._count = 0

    def _new(self, kind: str, **kw) -> Material:
        self._count += 1
        seed = int(self.rng.integers(0, 2**31 - 1))
        return Material(name=f"{kind}_{self._count}", texture_seed=seed, **kw)

    def _jitter(self, color, amount=0.06) -> tuple[float, float, float]:
        c = np.clip(np.asarray(color) + self.rng.uniform(-amount, amount, 3), 0.0, 1.0)
        return tuple(float(x) for x in c)

    def _pick(self, options):
        return options[int(self.rng.integers(len(options)))]

    # walls, floors, ceilings
    def paint(self) -> Material:
        base = self._pick([(0.92, 0.91, 0.87), (0.88, 0.85, 0.78), (0.82, 0.84, 0.85), (0.80, 0.86, 0.82),
                           (0.86, 0.80, 0.72), (0.78, 0.82, 0.88), (0.93, 0.93, 0.93), (0.75, 0.62, 0.52)])
        if self.rng.random() < 0.15:
            return self._new("wallpaper", color=self._jitter(base, 0.03), color2=self._jitter(base, 0.08),
                             pattern="stripes", pattern_scale=float(self.rng.uniform(0.05, 0.15)))
        return self._new("paint", color=self._jitter(base, 0.03), pattern="plain")

    def ceiling(self) -> Material:
        return self._new("ceiling", color=self._jitter((0.95, 0.95, 0.94), 0.02), pattern="plain")

    def wood_floor(self) -> Material:
        base = self._pick([(0.62, 0.45, 0.30), (0.75, 0.60, 0.42), (0.45, 0.30, 0.20), (0.80, 0.72, 0.58)])
        glossy = self.rng.random() < 0.35
        # Varnished wood shows highlights but still returns depth: not flagged specular.
        return self._new("wood_floor", color=self._jitter(base), color2=self._jitter(np.asarray(base) * 0.8),
                         pattern="wood", pattern_scale=float(self.rng.uniform(0.12, 0.22)),
                         specular_strength=0.35 if glossy else 0.05, shininess=60.0)

    def tiles(self, glossy: bool | None = None) -> Material:
        glossy = bool(self.rng.random() < 0.5) if glossy is None else glossy
        base = self._pick([(0.85, 0.85, 0.82), (0.70, 0.70, 0.72), (0.80, 0.74, 0.64), (0.55, 0.58, 0.60)])
        checker = self.rng.random() < 0.3
        c2 = self._jitter((0.2, 0.2, 0.22)) if checker else self._jitter(base, 0.05)
        # Only polished tiles are mirror-like enough to lose the IR pattern.
        polished = glossy and bool(self.rng.random() < 0.4)
        return self._new("tiles", color=self._jitter(base, 0.04), color2=c2, pattern="checker" if checker else "tiles",
                         pattern_scale=float(self.rng.uniform(0.25, 0.6)), specular=polished,
                         specular_strength=0.5 if glossy else 0.05, shininess=80.0)

    def carpet(self) -> Material:
        base = self._pick([(0.45, 0.45, 0.48), (0.30, 0.35, 0.45), (0.55, 0.50, 0.42), (0.35, 0.40, 0.35)])
        return self._new("carpet", color=self._jitter(base), pattern="noise", pattern_scale=0.02)

    def concrete(self) -> Material:
        return self._new("concrete", color=self._jitter((0.58, 0.58, 0.56), 0.05), pattern="noise",
                         pattern_scale=0.03)

    def marble(self, glossy: bool = True) -> Material:
        base = self._pick([(0.90, 0.89, 0.86), (0.25, 0.25, 0.27), (0.85, 0.80, 0.72)])
        return self._new("marble", color=self._jitter(base, 0.03), color2=self._jitter(np.asarray(base) * 0.7),
                         pattern="marble", pattern_scale=0.3, specular=glossy, specular_strength=0.6,
                         shininess=100.0, dark=bool(np.mean(base) < 0.3))

    # furniture
    def wood(self) -> Material:
        base = self._pick([(0.70, 0.55, 0.38), (0.50, 0.34, 0.22), (0.85, 0.75, 0.60), (0.35, 0.22, 0.14)])
        return self._new("wood", color=self._jitter(base), color2=self._jitter(np.asarray(base) * 0.82),
                         pattern="wood", pattern_scale=float(self.rng.uniform(0.15, 0.4)), specular_strength=0.08)

    def laminate(self) -> Material:
        base = self._pick([(0.92, 0.92, 0.90), (0.75, 0.75, 0.74), (0.60, 0.62, 0.65), (0.88, 0.85, 0.78)])
        return self._new("laminate", color=self._jitter(base, 0.03), pattern="plain", specular_strength=0.1)

    def fabric(self) -> Material:
        base = self._pick([(0.35, 0.38, 0.45), (0.55, 0.25, 0.22), (0.30, 0.45, 0.35), (0.70, 0.65, 0.55),
                           (0.50, 0.50, 0.52), (0.25, 0.30, 0.50), (0.75, 0.55, 0.30)])
        return self._new("fabric", color=self._jitter(base), pattern="noise", pattern_scale=0.01)

    def bedding(self) -> Material:
        base = self._pick([(0.92, 0.92, 0.90), (0.70, 0.78, 0.88), (0.85, 0.75, 0.70), (0.60, 0.70, 0.60)])
        if self.rng.random() < 0.4:
            return self._new("bedding", color=self._jitter(base, 0.03), color2=self._jitter(np.asarray(base) * 0.75),
                             pattern="stripes", pattern_scale=float(self.rng.uniform(0.04, 0.12)))
        return self._new("bedding", color=self._jitter(base, 0.03), pattern="noise", pattern_scale=0.01)

    def leather(self) -> Material:
        if self.rng.random() < 0.6:
            return self._new("black_leather", color=self._jitter((0.05, 0.05, 0.05), 0.02), pattern="noise",
                             pattern_scale=0.01, dark=True, specular=True, specular_strength=0.4, shininess=30.0)
        return self._new("leather", color=self._jitter((0.45, 0.28, 0.16)), pattern="noise", pattern_scale=0.01,
                         specular=True, specular_strength=0.35, shininess=30.0)

    def metal(self) -> Material:
        return self._new("steel", color=self._jitter((0.72, 0.73, 0.75), 0.04), pattern="plain", specular=True,
                         specular_strength=0.9, shininess=120.0)

    def painted_metal(self) -> Material:
        """Powder-coated metal (shelving, frames): glossy to look at, but returns depth."""
        base = self._pick([(0.85, 0.45, 0.1), (0.2, 0.35, 0.6), (0.55, 0.57, 0.6), (0.9, 0.9, 0.88)])
        return self._new("painted_metal", color=self._jitter(base, 0.04), pattern="plain", specular_strength=0.3,
                         shininess=40.0)

    def black_metal(self) -> Material:
        return self._new("black_metal", color=self._jitter((0.06, 0.06, 0.07), 0.02), pattern="plain", dark=True,
                         specular=True, specular_strength=0.5, shininess=60.0)

    def screen(self) -> Material:
        return self._new("screen", color=(0.02, 0.02, 0.025), pattern="plain", dark=True, specular=True,
                         specular_strength=0.9, shininess=200.0)

    def glass(self) -> Material:
        return self._new("glass", color=self._jitter((0.80, 0.90, 0.88), 0.03), pattern="plain", transparent=True,
                         specular=True, specular_strength=0.8, shininess=200.0,
                         opacity=float(self.rng.uniform(0.08, 0.2)))

    def mirror(self) -> Material:
        return self._new("mirror", color=(0.85, 0.86, 0.87), pattern="plain", specular=True, specular_strength=1.0,
                         shininess=300.0, reflectivity=float(self.rng.uniform(0.75, 0.9)))

    def plastic(self) -> Material:
        base = self._pick([(0.85, 0.20, 0.15), (0.15, 0.45, 0.75), (0.95, 0.80, 0.20), (0.90, 0.90, 0.88),
                           (0.20, 0.60, 0.30)])
        return self._new("plastic", color=self._jitter(base), pattern="plain", specular_strength=0.3, shininess=50.0)

    def cardboard(self) -> Material:
        return self._new("cardboard", color=self._jitter((0.66, 0.50, 0.33), 0.04), pattern="noise",
                         pattern_scale=0.05)

    def books(self) -> Material:
        return self._new("books", color=(0.5, 0.3, 0.2), pattern="books", pattern_scale=0.035)

    def foliage(self) -> Material:
        return self._new("foliage", color=self._jitter((0.20, 0.42, 0.16), 0.05),
                         color2=self._jitter((0.10, 0.25, 0.08), 0.03), pattern="foliage", pattern_scale=0.05)

    def terracotta(self) -> Material:
        return self._new("pot", color=self._jitter((0.70, 0.38, 0.24), 0.05), pattern="noise", pattern_scale=0.05)

    def artwork(self) -> Material:
        c1 = tuple(float(x) for x in self.rng.uniform(0.1, 0.95, 3))
        c2 = tuple(float(x) for x in self.rng.uniform(0.1, 0.95, 3))
        return self._new("artwork", color=c1, color2=c2, pattern=self._pick(["marble", "stripes", "checker"]),
                         pattern_scale=float(self.rng.uniform(0.05, 0.2)))

    def whiteboard(self) -> Material:
        return self._new("whiteboard", color=(0.95, 0.95, 0.96), pattern="plain", specular=True,
                         specular_strength=0.6, shininess=80.0)

    def light_fixture(self) -> Material:
        return self._new("light_fixture", color=(1.0, 0.98, 0.92), pattern="plain", emissive=2.5)

    # outdoors
    def sky(self) -> Material:
        return self._new("sky", color=self._jitter((0.62, 0.78, 0.95), 0.04), pattern="plain", emissive=1.6)

    def outdoor(self) -> Material:
        if self.rng.random() < 0.5:
            return self._new("trees", color=self._jitter((0.22, 0.40, 0.18), 0.05),
                             color2=self._jitter((0.12, 0.22, 0.10), 0.03), pattern="foliage", pattern_scale=0.4,
                             emissive=0.6)
        return self._new("facade", color=self._jitter((0.70, 0.55, 0.45), 0.06),
                         color2=self._jitter((0.55, 0.50, 0.48), 0.04), pattern="brick", pattern_scale=0.25,
                         emissive=0.6)

    def ground(self) -> Material:
        return self._new("ground", color=self._jitter((0.35, 0.45, 0.25), 0.05), pattern="noise",
                         pattern_scale=0.3, emissive=0.5)


# --------------------------------------------------------------------------------------
# Textures
# --------------------------------------------------------------------------------------

TEXTURE_SIZE = 256  # texels per side of a material's tileable texture


_LINEAR_LUT = np.power(np.linspace(0.0, 1.0, 4096), 2.2).astype(np.float32)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-ish (gamma 2.2) 0..1 to linear, through a 4096-entry table (float32)."""
    return _LINEAR_LUT[np.rint(np.clip(c, 0.0, 1.0) * 4095).astype(np.int32)]


def _tileable_noise(rng: np.random.Generator, n: int, sigma_px: float) -> np.ndarray:
    """Smooth, tileable Gaussian noise with unit standard deviation, (n, n).

    White noise low-pass filtered in the Fourier domain (a periodic Gaussian blur of
    ``sigma_px`` texels), so the result wraps seamlessly.
    """
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    sigma = max(sigma_px, 0.3)
    gain = np.exp(-2 * (np.pi * sigma) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    g = np.fft.irfft2(np.fft.rfft2(white) * gain[:, : n // 2 + 1], s=(n, n))
    return (g - g.mean()) / max(g.std(), 1e-9)


def texture_tile_m(mat: Material) -> float:
    """Edge length in metres of the square a material's texture covers before it repeats."""
    s = max(mat.pattern_scale, 1e-3)
    if mat.pattern in ("checker", "tiles", "wood", "stripes", "brick", "books"):
        k = max(1, round(2.0 / s))
        return k * s
    return 2.0


def material_texture(mat: Material, n: int = TEXTURE_SIZE) -> np.ndarray:
    """The material's tileable colour texture, (n, n, 3) float32 linear albedo in [0, 1].

    Axis 0 of the texture runs along the texture coordinate ``t``, axis 1 along ``s``
    (see :func:`pdcmap.data.render.texture_coordinates`); it spans :func:`texture_tile_m`
    metres per side. Results are cached (and read-only).
    """
    return _material_texture_cached(mat, int(n))


@functools.lru_cache(maxsize=1024)
def _material_texture_cached(mat: Material, n: int) -> np.ndarray:
    tex = _make_texture(mat, n)
    tex.flags.writeable = False
    return tex


def _make_texture(mat: Material, n: int) -> np.ndarray:
    rng = np.random.default_rng(mat.texture_seed)
    c1 = np.asarray(mat.color, dtype=np.float64)
    c2 = np.asarray(mat.color2 if mat.color2 is not None else mat.color, dtype=np.float64)
    tile = texture_tile_m(mat)
    k = max(1, int(round(tile / max(mat.pattern_scale, 1e-3))))  # pattern periods per tile
    t, s = np.meshgrid(np.arange(n) / n, np.arange(n) / n, indexing="ij")  # tile units 0..1
    p = mat.pattern
    px_per_m = n / tile

    def mix(w):
        return c1 * (1 - w)[..., None] + c2 * w[..., None]

    if p == "plain":
        img = c1 * (1 + 0.008 * _tileable_noise(rng, n, 24) + 0.006 * _tileable_noise(rng, n, 1.0))[..., None]
    elif p == "noise":
        fine = _tileable_noise(rng, n, max(0.4, mat.pattern_scale * px_per_m * 0.3))
        coarse = _tileable_noise(rng, n, 16)
        img = c1 * (1 + 0.10 * fine + 0.025 * coarse)[..., None]
    elif p in ("checker", "tiles"):
        cs, ct = np.floor(s * k), np.floor(t * k)
        fs, ft = s * k - cs, t * k - ct
        if p == "checker":
            img = mix(((cs + ct) % 2).astype(np.float64))
        else:
            jitter = rng.uniform(-0.05, 0.05, (k, k))[ct.astype(int) % k, cs.astype(int) % k]
            img = c1 * (1 + jitter)[..., None]
        grout = (np.minimum(np.minimum(fs, 1 - fs), np.minimum(ft, 1 - ft)) < 0.025)
        img = img * (1 + 0.03 * _tileable_noise(rng, n, 3))[..., None]
        img[grout] = img[grout] * 0.55 + 0.25
    elif p == "wood":
        row = np.floor(t * k)
        ft = t * k - row
        offsets = rng.uniform(0, 1, k)
        lengths = rng.integers(1, 4, k)
        along = (s + offsets[row.astype(int) % k]) * lengths[row.astype(int) % k]
        seam = (np.minimum(ft, 1 - ft) < 0.03) | (np.minimum(along % 1, 1 - along % 1) < 0.004)
        warp = _tileable_noise(rng, n, 6)
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (ft * 3 + 0.6 * warp) + 3 * row)
        tone = rng.uniform(-0.07, 0.07, k)[row.astype(int) % k]
        img = mix(0.6 * grain) * (1 + tone)[..., None]
        img[seam] *= 0.6
    elif p == "stripes":
        img = mix(((np.floor(s * k)) % 2).astype(np.float64))
        img = img * (1 + 0.02 * _tileable_noise(rng, n, 4))[..., None]
    elif p == "marble":
        warp = _tileable_noise(rng, n, 12) + 0.5 * _tileable_noise(rng, n, 4)
        vein = np.abs(np.sin(2 * np.pi * (s + t) * 2 + 2.5 * warp)) ** 0.25
        img = mix(1 - vein)
    elif p == "brick":
        row = np.floor(t * k * 2)
        ft = t * k * 2 - row
        shifted = s * k + 0.5 * (row % 2)
        fs = shifted - np.floor(shifted)
        mortar = (np.minimum(ft, 1 - ft) < 0.06) | (np.minimum(fs, 1 - fs) < 0.03)
        tone = rng.uniform(-0.1, 0.1, (2 * k, k))[row.astype(int) % (2 * k), np.floor(shifted).astype(int) % k]
        img = c1 * (1 + tone)[..., None]
        img[mortar] = c2
    elif p == "books":
        # Book spines: one random colour per column, dark gaps, a band across some spines.
        col = np.floor(s * k).astype(int) % k
        colours = rng.uniform(0.08, 0.85, (k, 3)) * rng.uniform(0.5, 1.0, (k, 1))
        img = colours[col].copy()
        band = (np.abs(((t * 12) % 1) - 0.5) < 0.06) & (rng.random(k) < 0.5)[col]
        img[band] = img[band] * 0.5 + 0.4
        gap = (s * k - np.floor(s * k)) < 0.08
        img[gap] *= 0.35
    elif p == "foliage":
        n1 = _tileable_noise(rng, n, max(0.5, mat.pattern_scale * px_per_m * 0.25))
        n2 = _tileable_noise(rng, n, 12)
        img = mix(np.clip(0.5 + 0.35 * n1 + 0.2 * n2, 0, 1))
    else:
        raise ValueError(f"unknown texture pattern {p!r} of material {mat.name}")
    return _srgb_to_linear(img)


# --------------------------------------------------------------------------------------
# Layout helpers: placement of furniture inside a room
# --------------------------------------------------------------------------------------


def _footprint_aabb(x: float, y: float, w: float, d: float, yaw: float) -> tuple[float, float, float, float]:
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    hx = 0.5 * (w * c + d * s)
    hy = 0.5 * (w * s + d * c)
    return (x - hx, y - hy, x + hx, y + hy)


def _overlap(a, b, margin: float = 0.0) -> bool:
    return not (a[2] + margin <= b[0] or b[2] + margin <= a[0] or a[3] + margin <= b[1] or b[3] + margin <= a[1])


# Yaw that turns a piece's front (+y local) away from each wall, into the room.
_SIDE_YAW = {"S": 0.0, "N": math.pi, "W": -math.pi / 2, "E": math.pi / 2}


class _Placer:
    """Rejection-samples non-overlapping furniture footprints inside a room interior."""

    def __init__(self, inner: tuple[float, float, float, float], rng: np.random.Generator,
                 keepout: list[tuple[float, float, float, float]], windows: dict[str, list[tuple[float, float]]]):
        self.inner = inner
        self.rng = rng
        self.taken: list[tuple[float, float, float, float]] = list(keepout)
        self.windows = windows

    def fits(self, box, margin: float) -> bool:
        x0, y0, x1, y1 = self.inner
        if box[0] < x0 - 1e-9 or box[1] < y0 - 1e-9 or box[2] > x1 + 1e-9 or box[3] > y1 + 1e-9:
            return False
        return not any(_overlap(box, t, margin) for t in self.taken)

    def reserve(self, box) -> None:
        self.taken.append(box)

    def against_wall(self, w: float, d: float, sides=SIDES, tall: bool = False, gap: float = 0.02,
                     margin: float = 0.1, tries: int = 40, center: bool = False):
        """Place a ``w`` x ``d`` piece with its back to a wall; returns ``(x, y, yaw, side)`` or None."""
        x0, y0, x1, y1 = self.inner
        sides = list(sides)
        for _ in range(tries):
            side = sides[int(self.rng.integers(len(sides)))]
            along_lo, along_hi = (x0, x1) if side in "SN" else (y0, y1)
            if along_hi - along_lo < w:
                continue
            a = 0.5 * (along_lo + along_hi) if center else self.rng.uniform(along_lo + w / 2, along_hi - w / 2)
            if side == "S":
                x, y = a, y0 + gap + d / 2
            elif side == "N":
                x, y = a, y1 - gap - d / 2
            elif side == "W":
                x, y = x0 + gap + d / 2, a
            else:
                x, y = x1 - gap - d / 2, a
            yaw = _SIDE_YAW[side]
            box = _footprint_aabb(x, y, w, d, yaw)
            if tall and any(min(a + w / 2, s1) > max(a - w / 2, s0) for s0, s1 in self.windows.get(side, [])):
                continue
            if self.fits(box, margin):
                self.reserve(box)
                return x, y, yaw, side
        return None

    def anywhere(self, w: float, d: float, wall_margin: float = 0.5, margin: float = 0.4, yaw=None,
                 tries: int = 40):
        """Place a ``w`` x ``d`` piece away from the walls; returns ``(x, y, yaw)`` or None."""
        x0, y0, x1, y1 = self.inner
        for _ in range(tries):
            th = float(self.rng.uniform(-math.pi, math.pi)) if yaw is None else float(yaw)
            hx, hy = (np.array(_footprint_aabb(0, 0, w, d, th))[2:])
            lo_x, hi_x = x0 + wall_margin + hx, x1 - wall_margin - hx
            lo_y, hi_y = y0 + wall_margin + hy, y1 - wall_margin - hy
            if lo_x > hi_x or lo_y > hi_y:
                continue
            x, y = self.rng.uniform(lo_x, hi_x), self.rng.uniform(lo_y, hi_y)
            box = _footprint_aabb(x, y, w, d, th)
            if self.fits(box, margin):
                self.reserve(box)
                return x, y, th
        return None


# --------------------------------------------------------------------------------------
# Furniture (all dimensions in metres; local frame of _Piece)
# --------------------------------------------------------------------------------------


def table(p: _Piece, w, d, h, top, legs, glass_top: Material | None = None, round_legs=False) -> None:
    t = 0.03 if glass_top is None else 0.012
    p.box(0, 0, h - t, w, d, t, glass_top or top)
    lw = 0.045
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = sx * (w / 2 - 0.06), sy * (d / 2 - 0.06)
            if round_legs:
                p.cyl(lx, ly, 0, lw / 2, h - t, legs, segments=8)
            else:
                p.box(lx, ly, 0, lw, lw, h - t, legs)
    if glass_top is not None:  # frame under the glass
        p.box(0, d / 2 - 0.05, h - t - 0.04, w - 0.1, 0.03, 0.04, legs)
        p.box(0, -d / 2 + 0.05, h - t - 0.04, w - 0.1, 0.03, 0.04, legs)


def chair(p: _Piece, seat, frame, w=0.45, seat_h=0.46, back_h=0.88) -> None:
    d = w
    p.box(0, 0, seat_h - 0.04, w, d, 0.04, seat)
    for sx in (-1, 1):
        for sy in (-1, 1):
            p.box(sx * (w / 2 - 0.03), sy * (d / 2 - 0.03), 0, 0.03, 0.03, seat_h - 0.04, frame)
    p.box(0, -d / 2 + 0.02, seat_h, w, 0.03, back_h - seat_h, seat)


def office_chair(p: _Piece, seat, frame) -> None:
    p.cyl(0, 0, 0, 0.3, 0.05, frame, segments=10)
    p.cyl(0, 0, 0.05, 0.03, 0.38, frame, segments=8)
    p.box(0, 0, 0.43, 0.5, 0.48, 0.07, seat)
    p.box(0, -0.22, 0.55, 0.46, 0.06, 0.5, seat)


def shelf(p: _Piece, w, d, h, body, books: Material | None, boards: int | None = None, rng=None) -> None:
    t = 0.02
    p.box(-w / 2 + t / 2, 0, 0, t, d, h, body)
    p.box(w / 2 - t / 2, 0, 0, t, d, h, body)
    p.box(0, -d / 2 + 0.005, 0, w - 2 * t, 0.01, h, body)
    n = boards or max(3, int(h / 0.38))
    pitch = (h - t) / n
    for i in range(n + 1):
        p.box(0, 0, i * pitch, w - 2 * t, d, t, body)
        if books is not None and i < n and (rng is None or rng.random() < 0.8):
            bh = pitch * 0.85
            bw = (w - 2 * t) * (0.5 + 0.5 * (rng.random() if rng is not None else 1.0))
            p.box(-(w - 2 * t - bw) / 2, 0.01, i * pitch + t, bw, d * 0.8, bh - t, books)


def cabinet(p: _Piece, w, d, h, body, handle, doors: int = 2, z0: float = 0.0) -> None:
    p.box(0, 0, z0, w, d, h, body)
    for i in range(doors):
        cx = -w / 2 + (i + 0.5) * w / doors
        p.box(cx, d / 2 + 0.005, z0 + 0.02, w / doors - 0.01, 0.012, h - 0.04, body, obstacle=False)
        hx = cx + (0.35 if i % 2 == 0 else -0.35) * w / doors
        p.box(hx, d / 2 + 0.02, z0 + h * 0.45, 0.015, 0.02, 0.12, handle, obstacle=False)


def bed(p: _Piece, w, l, frame, mattress, bedding, pillow) -> None:
    # Headboard against the wall at local y = -l/2; the bed extends along +y.
    p.box(0, 0, 0, w, l, 0.3, frame)
    p.box(0, 0.02, 0.3, w - 0.04, l - 0.06, 0.2, mattress)
    p.box(0, 0.22, 0.5, w - 0.02, l - 0.5, 0.05, bedding)
    p.box(0, -l / 2 + 0.03, 0, w + 0.04, 0.06, 1.0, frame)
    n_pillows = 2 if w > 1.2 else 1
    for i in range(n_pillows):
        px = -w / 2 + (i + 0.5) * w / n_pillows
        p.box(px, -l / 2 + 0.3, 0.5, w / n_pillows - 0.12, 0.4, 0.12, pillow)


def sofa(p: _Piece, w, d, cover, feet) -> None:
    p.box(0, 0, 0.08, w, d, 0.3, cover)
    for sx in (-1, 1):
        for sy in (-1, 1):
            p.box(sx * (w / 2 - 0.06), sy * (d / 2 - 0.06), 0, 0.05, 0.05, 0.08, feet)
    p.box(0, -d / 2 + 0.1, 0.38, w, 0.2, 0.45, cover)
    p.box(-w / 2 + 0.1, 0.05, 0.38, 0.2, d - 0.1, 0.22, cover)
    p.box(w / 2 - 0.1, 0.05, 0.38, 0.2, d - 0.1, 0.22, cover)
    n = 2 if w < 1.9 else 3
    inner = w - 0.4
    for i in range(n):
        p.box(-inner / 2 + (i + 0.5) * inner / n, 0.1, 0.38, inner / n - 0.02, d - 0.35, 0.1, cover)


def monitor(p: _Piece, x, y, z, w, screen, body) -> None:
    p.box(x, y, z, 0.2, 0.15, 0.01, body)
    p.box(x, y - 0.03, z, 0.04, 0.03, 0.25, body)
    p.box(x, y, z + 0.12, w, 0.03, w * 0.58, body)
    p.box(x, y + 0.017, z + 0.135, w - 0.03, 0.004, w * 0.58 - 0.03, screen, obstacle=False)


def plant(p: _Piece, pot, leaves, h=1.0) -> None:
    p.cyl(0, 0, 0, 0.18, 0.35, pot, segments=12)
    p.cyl(0, 0, 0.35, 0.3, h * 0.45, leaves, segments=10)
    p.cyl(0, 0, 0.35 + h * 0.45, 0.22, h * 0.3, leaves, segments=8)


def floor_lamp(p: _Piece, pole, shade) -> None:
    p.cyl(0, 0, 0, 0.15, 0.03, pole, segments=10)
    p.cyl(0, 0, 0.03, 0.015, 1.45, pole, segments=6)
    p.cyl(0, 0, 1.35, 0.2, 0.3, shade, segments=14)


def kitchen_run(p: _Piece, w, body, top, handle, oven: Material | None, sink: Material | None, rng) -> None:
    d, h = 0.6, 0.88
    p.box(0, 0, 0.1, w, d - 0.05, h - 0.1, body)
    p.box(0, -0.025, 0, w, d - 0.1, 0.1, handle)  # plinth
    p.box(0, 0.01, h, w, d + 0.02, 0.04, top)
    n = max(1, int(round(w / 0.6)))
    for i in range(n):
        cx = -w / 2 + (i + 0.5) * w / n
        p.box(cx, d / 2 - 0.02, 0.12, w / n - 0.01, 0.012, h - 0.14, body, obstacle=False)
        p.box(cx, d / 2 - 0.005, h - 0.12, 0.14, 0.015, 0.015, handle, obstacle=False)
    if oven is not None and n >= 2:
        cx = -w / 2 + (int(rng.integers(n)) + 0.5) * w / n
        p.box(cx, d / 2 - 0.01, 0.2, w / n - 0.06, 0.01, 0.5, oven, obstacle=False)
        p.box(cx, 0, h + 0.04, w / n - 0.1, 0.5, 0.01, oven, obstacle=False)
    if sink is not None and w >= 1.2:
        p.box(-w / 2 + 0.6, 0.02, h + 0.04, 0.5, 0.4, 0.012, sink, obstacle=False)
        p.cyl(-w / 2 + 0.6, -0.22, h + 0.04, 0.015, 0.3, sink, obstacle=False, segments=8)


# --------------------------------------------------------------------------------------
# Room shells: walls with openings, windows, doors, floors, ceilings, lights
# --------------------------------------------------------------------------------------


@dataclass
class _Opening:
    side: str
    s0: float
    s1: float
    z0: float
    z1: float
    kind: str  # "door", "closed_door", "window"


@dataclass
class _RoomPlan:
    kind: str
    rect: tuple[float, float, float, float]
    height: float
    openings: list[_Opening] = field(default_factory=list)
    exterior: set = field(default_factory=set)

    def inner(self, half_t: float) -> tuple[float, float, float, float]:
        x0, y0, x1, y1 = self.rect
        return (x0 + half_t, y0 + half_t, x1 - half_t, y1 - half_t)


class _Builder:
    """State shared while generating one scene."""

    def __init__(self, family: str, seed: int, config: SceneConfig):
        self.family = family
        self.seed = seed
        self.config = config
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), SCENE_FAMILIES.index(family), 7]))
        self.mesh = MeshBuilder(config.cylinder_segments)
        self.pal = Palette(self.rng)
        self.lights: list[Light] = []
        self.rooms: list[Room] = []
        self.walkable: list[tuple[float, float, float, float]] = []
        self.half_t = config.wall_thickness / 2
        # Scene-wide materials, so rooms of an apartment share a style.
        self.fixture = self.pal.light_fixture()
        self.frame_mat = self.pal.laminate()
        self.door_mat = self.pal.wood() if self.rng.random() < 0.5 else self.pal.laminate()
        self.handle = self.pal.metal()
        self.glass_for_windows = self.pal.glass()

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def uniform(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, max(lo, hi)))

    # ---- shells -------------------------------------------------------------------------

    def shell(self, plan: _RoomPlan, wall: Material, floor: Material, ceiling: Material) -> None:
        """Floor, ceiling and the four (half-thickness) walls of a room with its openings."""
        x0, y0, x1, y1 = plan.rect
        t = self.half_t
        H = plan.height
        b = self.mesh
        b.quad([(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)], floor)
        b.quad([(x0, y0, H), (x0, y1, H), (x1, y1, H), (x1, y0, H)], ceiling)
        for side in SIDES:
            if side in "SN":
                lo, hi = x0, x1
            else:
                lo, hi = y0 + t, y1 - t
            ops = sorted((o for o in plan.openings if o.side == side), key=lambda o: o.s0)
            self._wall_side(plan, side, lo, hi, ops, wall)
        ix0, iy0, ix1, iy1 = plan.inner(t)
        self.walkable.append((ix0, iy0, ix1, iy1))
        self.rooms.append(Room(plan.kind, plan.rect, H))

    def _wall_box(self, side: str, rect, s0: float, s1: float, z0: float, z1: float, mat: Material,
                  depth0: float = 0.0, depth1: float | None = None) -> None:
        """A wall piece on ``side`` spanning ``[s0, s1]`` along it and ``[depth0, depth1]`` inward."""
        if s1 - s0 <= 1e-6 or z1 - z0 <= 1e-6:
            return
        x0, y0, x1, y1 = rect
        depth1 = self.half_t if depth1 is None else depth1
        th = depth1 - depth0
        mid = 0.5 * (depth0 + depth1)
        sc = 0.5 * (s0 + s1)
        if side == "S":
            c, size = (sc, y0 + mid, 0.5 * (z0 + z1)), (s1 - s0, th, z1 - z0)
        elif side == "N":
            c, size = (sc, y1 - mid, 0.5 * (z0 + z1)), (s1 - s0, th, z1 - z0)
        elif side == "W":
            c, size = (x0 + mid, sc, 0.5 * (z0 + z1)), (th, s1 - s0, z1 - z0)
        else:
            c, size = (x1 - mid, sc, 0.5 * (z0 + z1)), (th, s1 - s0, z1 - z0)
        self.mesh.box(c, size, mat)

    def _wall_side(self, plan: _RoomPlan, side: str, lo: float, hi: float, ops: list[_Opening], wall) -> None:
        H = plan.height
        cursor = lo
        for o in ops:
            self._wall_box(side, plan.rect, cursor, o.s0, 0, H, wall)
            self._wall_box(side, plan.rect, o.s0, o.s1, 0, o.z0, wall)
            self._wall_box(side, plan.rect, o.s0, o.s1, o.z1, H, wall)
            self._opening_fill(plan, o)
            cursor = o.s1
        self._wall_box(side, plan.rect, cursor, hi, 0, H, wall)

    def _opening_fill(self, plan: _RoomPlan, o: _Opening) -> None:
        t = self.half_t
        rect = plan.rect
        if o.kind == "window":
            # Glass in the middle of the wall; frame and sill on the inside.
            self._wall_box(o.side, rect, o.s0, o.s1, o.z0, o.z1, self.glass_for_windows, t * 0.45, t * 0.55)
            f = 0.05
            self._wall_box(o.side, rect, o.s0, o.s1, o.z0 - 0.02, o.z0 + f, self.frame_mat, 0.0, t + 0.04)
            self._wall_box(o.side, rect, o.s0, o.s1, o.z1 - f, o.z1, self.frame_mat, t * 0.3, t * 0.7)
            self._wall_box(o.side, rect, o.s0, o.s0 + f, o.z0, o.z1, self.frame_mat, t * 0.3, t * 0.7)
            self._wall_box(o.side, rect, o.s1 - f, o.s1, o.z0, o.z1, self.frame_mat, t * 0.3, t * 0.7)
            if o.s1 - o.s0 > 1.4:  # mullion
                m = 0.5 * (o.s0 + o.s1)
                self._wall_box(o.side, rect, m - f / 2, m + f / 2, o.z0, o.z1, self.frame_mat, t * 0.3, t * 0.7)
        elif o.kind == "closed_door":
            self._wall_box(o.side, rect, o.s0, o.s1, o.z0, o.z1, self.door_mat, t * 0.3, t)
            h = o.s1 - 0.08 if self.chance(0.5) else o.s0 + 0.08
            self._wall_box(o.side, rect, h - 0.06, h + 0.06, 1.0, 1.03, self.handle, t, t + 0.05)
            self._wall_box(o.side, rect, o.s0 - 0.04, o.s0, 0, o.z1 + 0.04, self.frame_mat, t, t + 0.015)
            self._wall_box(o.side, rect, o.s1, o.s1 + 0.04, 0, o.z1 + 0.04, self.frame_mat, t, t + 0.015)
            self._wall_box(o.side, rect, o.s0 - 0.04, o.s1 + 0.04, o.z1, o.z1 + 0.04, self.frame_mat, t, t + 0.015)
        else:  # open doorway: frame trims on this side, and the walkable opening
            self._wall_box(o.side, rect, o.s0 - 0.04, o.s0, 0, o.z1 + 0.04, self.frame_mat, t, t + 0.015)
            self._wall_box(o.side, rect, o.s1, o.s1 + 0.04, 0, o.z1 + 0.04, self.frame_mat, t, t + 0.015)
            self._wall_box(o.side, rect, o.s0 - 0.04, o.s1 + 0.04, o.z1, o.z1 + 0.04, self.frame_mat, t, t + 0.015)
            x0, y0, x1, y1 = rect
            if o.side == "S":
                self.walkable.append((o.s0, y0 - 1e-3, o.s1, y0 + t + 1e-3))
            elif o.side == "N":
                self.walkable.append((o.s0, y1 - t - 1e-3, o.s1, y1 + 1e-3))
            elif o.side == "W":
                self.walkable.append((x0 - 1e-3, o.s0, x0 + t + 1e-3, o.s1))
            else:
                self.walkable.append((x1 - t - 1e-3, o.s0, x1 + 1e-3, o.s1))

    def add_windows(self, plan: _RoomPlan, sides, min_w=0.9, max_w=2.4, sill=(0.75, 1.0), top=(1.9, 2.3),
                    max_count=3) -> None:
        """Cut windows into the given exterior sides, avoiding doors and corners."""
        x0, y0, x1, y1 = plan.rect
        for side in sides:
            lo, hi = (x0, x1) if side in "SN" else (y0, y1)
            length = hi - lo
            count = int(self.rng.integers(1, max_count + 1)) if length > 3.5 else 1
            slots = np.linspace(lo, hi, count + 1)
            for a, c in zip(slots[:-1], slots[1:]):
                w = min(self.uniform(min_w, max_w), (c - a) - 0.6)
                if w < min_w * 0.8:
                    continue
                s0 = self.uniform(a + 0.3, max(a + 0.3, c - 0.3 - w))
                z0, z1 = self.uniform(*sill), min(self.uniform(*top), plan.height - 0.2)
                cand = _Opening(side, s0, s0 + w, z0, z1, "window")
                if any(o.side == side and o.s0 - 0.3 < cand.s1 and cand.s0 < o.s1 + 0.3 for o in plan.openings):
                    continue
                plan.openings.append(cand)

    def add_closed_door(self, plan: _RoomPlan, sides) -> None:
        x0, y0, x1, y1 = plan.rect
        for _ in range(20):
            side = sides[int(self.rng.integers(len(sides)))]
            lo, hi = (x0, x1) if side in "SN" else (y0, y1)
            w = self.uniform(0.85, 1.0)
            if hi - lo < w + 1.0:
                continue
            s0 = self.uniform(lo + 0.4, hi - 0.4 - w)
            cand = _Opening(side, s0, s0 + w, 0.0, DOOR_HEIGHT, "closed_door")
            if any(o.side == side and o.s0 - 0.3 < cand.s1 and cand.s0 < o.s1 + 0.3 for o in plan.openings):
                continue
            plan.openings.append(cand)
            return

    def ceiling_lights(self, plan: _RoomPlan, spacing: float = 3.2) -> None:
        ix0, iy0, ix1, iy1 = plan.inner(self.half_t)
        w, d = ix1 - ix0, iy1 - iy0
        nx, ny = max(1, int(round(w / spacing))), max(1, int(round(d / spacing)))
        warm = self.rng.uniform(0.0, 0.12)
        colour = (1.0, 1.0 - warm * 0.6, 1.0 - warm)
        for i in range(nx):
            for j in range(ny):
                x = ix0 + (i + 0.5) * w / nx
                y = iy0 + (j + 0.5) * d / ny
                self.mesh.cylinder((x, y, plan.height - 0.03), 0.18, 0.03, self.fixture, obstacle=False, segments=12)
                self.lights.append(Light((x, y, plan.height - 0.3), float(self.rng.uniform(0.8, 1.2)), colour))

    def keepout_and_windows(self, plan: _RoomPlan):
        """Door zones no furniture may block and window spans tall furniture must avoid."""
        x0, y0, x1, y1 = plan.inner(self.half_t)
        keep = []
        windows: dict[str, list[tuple[float, float]]] = {s: [] for s in SIDES}
        for o in plan.openings:
            if o.kind == "window":
                windows[o.side].append((o.s0, o.s1))
                continue
            depth = 1.1
            if o.side == "S":
                keep.append((o.s0 - 0.25, y0, o.s1 + 0.25, y0 + depth))
            elif o.side == "N":
                keep.append((o.s0 - 0.25, y1 - depth, o.s1 + 0.25, y1))
            elif o.side == "W":
                keep.append((x0, o.s0 - 0.25, x0 + depth, o.s1 + 0.25))
            else:
                keep.append((x1 - depth, o.s0 - 0.25, x1, o.s1 + 0.25))
        return keep, windows

    # ---- decoration shared by room kinds ------------------------------------------------------

    def wall_art(self, plan: _RoomPlan, placer: _Placer, count: int) -> None:
        """Pictures (and a mirror, sometimes) hung on free wall stretches; no floor footprint."""
        x0, y0, x1, y1 = plan.inner(self.half_t)
        for k in range(count):
            mirror = k == 0 and self.chance(self.config.mirror_probability)
            w = self.uniform(0.5, 1.0) if mirror else self.uniform(0.4, 1.2)
            h = self.uniform(0.8, 1.6) if mirror else self.uniform(0.35, 0.9)
            for _ in range(15):
                side = SIDES[int(self.rng.integers(4))]
                lo, hi = (x0, x1) if side in "SN" else (y0, y1)
                if hi - lo < w + 0.6:
                    continue
                a = self.uniform(lo + w / 2 + 0.3, hi - w / 2 - 0.3)
                if any(min(a + w / 2, s1 + 0.2) > max(a - w / 2, s0 - 0.2) for s0, s1 in placer.windows.get(side, [])):
                    continue
                if any(o.side == side and o.kind != "window" and min(a + w / 2, o.s1 + 0.3) > max(a - w / 2, o.s0 - 0.3)
                       for o in plan.openings):
                    continue
                zc = self.uniform(1.2, 1.4) if mirror else self.uniform(1.3, 1.7)
                zc = min(zc, plan.height - h / 2 - 0.15)
                yaw = _SIDE_YAW[side]
                px, py = {"S": (a, y0), "N": (a, y1), "W": (x0, a), "E": (x1, a)}[side]
                p = _Piece(self.mesh, px, py, yaw)
                p.box(0, 0.015, zc - h / 2, w + 0.06, 0.03, h + 0.06, self.frame_mat if mirror else self.pal.wood(),
                      obstacle=False)
                p.box(0, 0.032, zc - h / 2 + 0.02, w - 0.02, 0.006, h - 0.02,
                      self.pal.mirror() if mirror else self.pal.artwork(), obstacle=False)
                break

    def plants(self, placer: _Placer, count: int) -> None:
        pot, leaves = self.pal.terracotta(), self.pal.foliage()
        for _ in range(count):
            spot = placer.against_wall(0.6, 0.6, gap=0.05)
            if spot:
                plant(_Piece(self.mesh, spot[0], spot[1], spot[2]), pot, leaves, h=self.uniform(0.7, 1.5))

    def rug(self, x, y, w, d, yaw) -> None:
        self.mesh.box((x, y, 0.004), (w, d, 0.008), self.pal.fabric() if self.chance(0.5) else self.pal.artwork(),
                      yaw=yaw, obstacle=False)

    def n(self, k: float) -> int:
        """A furniture count scaled by the configured density."""
        return int(round(k * self.config.furniture_density))

    # ---- backdrop and finishing -----------------------------------------------------------

    def backdrop(self, xy_bounds) -> None:
        """An outdoor ring (trees/facades, ground, sky) seen through the windows."""
        x0, y0, x1, y1 = xy_bounds
        dist = self.uniform(4.0, 12.0)
        X0, Y0, X1, Y1 = x0 - dist, y0 - dist, x1 + dist, y1 + dist
        b = self.mesh
        ground, sky, out = self.pal.ground(), self.pal.sky(), self.pal.outdoor()
        zg = -0.3
        b.quad([(X0, Y0, zg), (X1, Y0, zg), (X1, Y1, zg), (X0, Y1, zg)], ground)
        zt, zs = self.uniform(5.0, 12.0), 40.0
        corners = [(X0, Y0), (X1, Y0), (X1, Y1), (X0, Y1)]
        for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1]):
            b.quad([(ax, ay, zg), (ax, ay, zt), (bx, by, zt), (bx, by, zg)], out)
            b.quad([(ax, ay, zt), (ax, ay, zs), (bx, by, zs), (bx, by, zt)], sky)
        b.quad([(X0, Y0, zs), (X0, Y1, zs), (X1, Y1, zs), (X1, Y0, zs)], sky)
        # Sunlight through the windows, from high above the backdrop.
        self.lights.append(Light((x0 - dist * 0.5, y0 - dist * 0.7, 25.0), 6.0, (1.0, 0.97, 0.9)))

    def finish(self) -> Scene:
        v, f, fm = self.mesh.build()
        rooms = self.rooms
        lo = np.array([min(r.rect[0] for r in rooms), min(r.rect[1] for r in rooms), 0.0])
        hi = np.array([max(r.rect[2] for r in rooms), max(r.rect[3] for r in rooms), max(r.height for r in rooms)])
        return Scene(
            family=self.family,
            seed=int(self.seed),
            vertices=v,
            faces=f,
            face_material=fm,
            materials=list(self.mesh.materials),
            lights=list(self.lights),
            rooms=list(rooms),
            walkable=list(self.walkable),
            obstacles=list(self.mesh.obstacles),
            bounds=np.stack([lo, hi]),
        )


# --------------------------------------------------------------------------------------
# Room furnishing, per kind
# --------------------------------------------------------------------------------------


def _furnish_office(sb: _Builder, plan: _RoomPlan, placer: _Placer) -> None:
    pal, b = sb.pal, sb.mesh
    desk_top = pal.laminate() if sb.chance(0.6) else pal.wood()
    legs = pal.black_metal() if sb.chance(0.5) else pal.metal()
    seat = pal.fabric()
    screen, body = pal.screen(), pal.black_metal()
    x0, y0, x1, y1 = plan.inner(sb.half_t)
    w, d = x1 - x0, y1 - y0
    # Desk pairs facing each other, in a grid of islands.
    dw, dd = sb.uniform(1.2, 1.6), sb.uniform(0.7, 0.8)
    isl_w, isl_d = dw * 2 + 0.1, dd * 2 + 1.5  # two desks side by side, chairs on both sides
    nx = max(1, int((w - 1.6) // (isl_w + 1.1)))
    ny = max(1, int((d - 1.6) // (isl_d + 0.6)))
    n_islands = min(nx * ny, max(1, sb.n(nx * ny)))
    for _ in range(n_islands):
        spot = placer.anywhere(isl_w, isl_d, wall_margin=0.8, margin=0.8,
                               yaw=0.0 if w >= d else math.pi / 2)
        if spot is None:
            break
        x, y, yaw = spot
        for side in (-1, 1):
            for k in (-1, 1):
                p = _Piece(b, x, y, yaw)
                cx, cy = k * (dw / 2 + 0.05), side * dd / 2
                dp = _Piece(b, *p._world(cx, cy), yaw + (0 if side < 0 else math.pi))
                table(dp, dw, dd, 0.74, desk_top, legs)
                monitor(dp, sb.uniform(-0.2, 0.2), -0.15, 0.74, sb.uniform(0.5, 0.65), screen, body)
                dp.box(0, 0.15, 0.74, 0.45, 0.15, 0.02, body, obstacle=False)
                if sb.chance(0.85):
                    turn = math.pi + sb.uniform(-0.5, 0.5)
                    cp = _Piece(b, *dp._world(sb.uniform(-0.2, 0.2), dd / 2 + 0.4), dp.yaw + turn)
                    office_chair(cp, seat, body)
    for _ in range(sb.n(sb.rng.integers(1, 4))):
        sw = sb.uniform(0.8, 1.2)
        spot = placer.against_wall(sw, 0.4, tall=True)
        if spot:
            shelf(_Piece(b, *spot[:3]), sw, 0.4, sb.uniform(1.6, 2.1), desk_top, pal.books(), rng=sb.rng)
    for _ in range(sb.n(sb.rng.integers(1, 3))):
        spot = placer.against_wall(0.8, 0.5)
        if spot:
            cabinet(_Piece(b, *spot[:3]), 0.8, 0.5, sb.uniform(0.7, 1.2), pal.laminate(), sb.handle)
    if sb.chance(0.5):
        spot = placer.against_wall(0.5, 0.45)
        if spot:
            _Piece(b, *spot[:3]).box(0, 0, 0, 0.5, 0.45, 0.4, pal.laminate())
            _Piece(b, *spot[:3]).box(0, 0, 0.4, 0.45, 0.4, 0.3, pal.plastic())  # printer
    if sb.chance(sb.config.glass_probability) and w > 4 and d > 4:
        # A glass partition with a metal frame, leaving a gap to walk through.
        gx = x0 + sb.uniform(0.35, 0.65) * w
        length = d * sb.uniform(0.3, 0.55)
        box = (gx - 0.05, y1 - length, gx + 0.05, y1)
        if placer.fits(box, 0.6):
            placer.reserve(box)
            glass = pal.glass()
            b.box((gx, y1 - length / 2, plan.height / 2 - 0.05), (0.012, length, plan.height - 0.2), glass)
            b.box((gx, y1 - length, plan.height / 2 - 0.05), (0.05, 0.05, plan.height - 0.2), legs)
            b.box((gx, y1 - length / 2, 0.025), (0.06, length, 0.05), legs)
    if sb.chance(0.6) and not placer.windows.get("S"):
        # A whiteboard centred on the south wall.
        wb_w = min(2.0, w * 0.4)
        _Piece(b, 0.5 * (x0 + x1), y0, 0.0).box(0, 0.015, 0.9, wb_w, 0.02, 1.1, pal.whiteboard(), obstacle=False)
    sb.plants(placer, sb.n(sb.rng.integers(1, 4)))
    sb.wall_art(plan, placer, sb.n(sb.rng.integers(0, 3)))


def _furnish_living(sb: _Builder, plan: _RoomPlan, placer: _Placer) -> None:
    pal, b = sb.pal, sb.mesh
    x0, y0, x1, y1 = plan.inner(sb.half_t)
    cover = pal.leather() if sb.chance(0.35) else pal.fabric()
    wood = pal.wood()
    sw = sb.uniform(1.7, 2.5)
    spot = placer.against_wall(sw, 0.9, sides=("S", "N") if x1 - x0 >= y1 - y0 else ("W", "E"), gap=0.1)
    if spot:
        x, y, yaw, side = spot
        sofa(_Piece(b, x, y, yaw), sw, 0.9, cover, wood)
        # Coffee table in front of the sofa, TV on the opposite wall.
        p = _Piece(b, x, y, yaw)
        ct = p._world(0, 0.45 + 0.5 + 0.3)
        ctw, ctd = sb.uniform(0.9, 1.3), sb.uniform(0.5, 0.7)
        box = _footprint_aabb(ct[0], ct[1], ctw, ctd, yaw)
        if placer.fits(box, 0.1):
            placer.reserve(box)
            if sb.chance(0.6):
                sb.rug(ct[0], ct[1], ctw + sb.uniform(1.0, 1.8), ctd + sb.uniform(1.0, 1.6), yaw)
            glass = pal.glass() if sb.chance(sb.config.glass_probability) else None
            legs = pal.black_metal() if glass else wood
            table(_Piece(b, ct[0], ct[1], yaw), ctw, ctd, 0.42, wood, legs, glass_top=glass)
        opposite = {"S": "N", "N": "S", "W": "E", "E": "W"}[side]
        tvs = placer.against_wall(sb.uniform(1.2, 1.8), 0.42, sides=(opposite,), gap=0.05)
        if tvs:
            tx, ty, tyaw, _ = tvs
            tp = _Piece(b, tx, ty, tyaw)
            stand_w = 1.5
            cabinet(tp, stand_w, 0.4, 0.45, wood if sb.chance(0.5) else pal.laminate(), sb.handle, doors=3)
            tvw = sb.uniform(0.9, 1.4)
            screen = pal.screen()
            tp.box(0, -0.05, 0.45, 0.3, 0.2, 0.05, screen)
            tp.box(0, -0.05, 0.5, 0.05, 0.05, 0.15, screen)
            tp.box(0, -0.05, 0.62, tvw, 0.05, tvw * 0.58, screen)
    for _ in range(sb.n(sb.rng.integers(0, 3))):
        spot = placer.anywhere(0.85, 0.85, wall_margin=0.3, margin=0.3)
        if spot:
            sofa(_Piece(b, *spot), 0.85, 0.85, pal.fabric(), wood)
    for _ in range(sb.n(sb.rng.integers(1, 3))):
        spot = placer.against_wall(sb.uniform(0.8, 1.6), 0.35, tall=True)
        if spot:
            shelf(_Piece(b, *spot[:3]), 1.0, 0.35, sb.uniform(1.4, 2.2), wood, pal.books(), rng=sb.rng)
    if (x1 - x0) * (y1 - y0) > 25 and sb.chance(0.8):
        # Dining corner in larger living rooms.
        tw, td = sb.uniform(1.2, 1.8), sb.uniform(0.8, 1.0)
        spot = placer.anywhere(tw + 1.0, td + 1.0, wall_margin=0.4, margin=0.3,
                               yaw=float(sb.rng.integers(2)) * math.pi / 2)
        if spot:
            x, y, yaw = spot
            table(_Piece(b, x, y, yaw), tw, td, 0.75, wood, wood)
            seat = pal.fabric() if sb.chance(0.5) else wood
            n_side = max(1, int(tw // 0.6))
            for side in (-1, 1):
                for i in range(n_side):
                    lx = -tw / 2 + (i + 0.5) * tw / n_side
                    pos = _Piece(b, x, y, yaw)._world(lx, side * (td / 2 + 0.15))
                    chair(_Piece(b, pos[0], pos[1], yaw + (0 if side < 0 else math.pi)), seat, wood)
    if sb.chance(0.7):
        spot = placer.against_wall(0.45, 0.45)
        if spot:
            floor_lamp(_Piece(b, *spot[:3]), pal.black_metal(), pal.bedding())
    sb.plants(placer, sb.n(sb.rng.integers(1, 4)))
    sb.wall_art(plan, placer, sb.n(sb.rng.integers(1, 4)))


def _furnish_bedroom(sb: _Builder, plan: _RoomPlan, placer: _Placer) -> None:
    pal, b = sb.pal, sb.mesh
    wood = pal.wood()
    bw = sb.uniform(1.4, 1.8) if sb.chance(0.7) else sb.uniform(0.9, 1.1)
    bl = 2.05
    spot = placer.against_wall(bw + 1.0, bl, gap=0.0)
    if spot:
        x, y, yaw, _ = spot
        p = _Piece(b, x, y, yaw)
        bed(p, bw, bl, wood, pal.bedding(), pal.bedding(), pal.bedding())
        for side in (-1, 1):
            ns = _Piece(b, *p._world(side * (bw / 2 + 0.27), -bl / 2 + 0.22), yaw)
            cabinet(ns, 0.45, 0.4, 0.5, wood, sb.handle, doors=1)
            if sb.chance(0.7):
                ns.cyl(0, 0, 0.5, 0.08, 0.03, pal.black_metal(), segments=10)
                ns.cyl(0, 0, 0.53, 0.012, 0.25, pal.black_metal(), segments=6)
                ns.cyl(0, 0, 0.7, 0.12, 0.18, pal.bedding(), segments=12)
        if sb.chance(0.5):
            r = p._world(0, 0.4)
            sb.rug(r[0], r[1], bw + 1.2, 1.6, yaw)
    ww = sb.uniform(1.0, 2.0)
    spot = placer.against_wall(ww, 0.6, tall=True)
    if spot:
        body = wood if sb.chance(0.5) else pal.laminate()
        cabinet(_Piece(b, *spot[:3]), ww, 0.6, sb.uniform(1.9, 2.2), body, sb.handle, doors=max(2, int(ww / 0.5)))
        if sb.chance(sb.config.mirror_probability):  # mirrored wardrobe door
            _Piece(b, *spot[:3]).box(-ww / 4, 0.312, 0.1, ww / 2 - 0.04, 0.004, 1.8, pal.mirror(), obstacle=False)
    if sb.chance(0.6):
        spot = placer.against_wall(1.1, 0.6)
        if spot:
            p = _Piece(b, *spot[:3])
            table(p, 1.1, 0.6, 0.75, wood, wood)
            cp = _Piece(b, *p._world(0, 0.5), spot[2] + math.pi)
            chair(cp, pal.fabric(), wood)
    if sb.chance(0.4):
        spot = placer.against_wall(0.8, 0.3, tall=True)
        if spot:
            shelf(_Piece(b, *spot[:3]), 0.8, 0.3, 1.8, wood, pal.books(), rng=sb.rng)
    sb.plants(placer, sb.n(sb.rng.integers(0, 2)))
    sb.wall_art(plan, placer, sb.n(sb.rng.integers(1, 3)))


def _furnish_kitchen(sb: _Builder, plan: _RoomPlan, placer: _Placer) -> None:
    pal, b = sb.pal, sb.mesh
    x0, y0, x1, y1 = plan.inner(sb.half_t)
    body = pal.laminate() if sb.chance(0.6) else pal.wood()
    top = pal.marble() if sb.chance(0.5) else pal.wood()
    steel = pal.metal()
    oven = pal.screen()
    sides = list(SIDES)
    sb.rng.shuffle(sides)
    runs = 0
    for side in sides[:2]:
        length = (x1 - x0) if side in "SN" else (y1 - y0)
        w = min(length - 0.1, sb.uniform(1.8, 3.6))
        spot = placer.against_wall(w, 0.62, sides=(side,), gap=0.0, margin=0.0)
        if spot is None:
            continue
        x, y, yaw, _ = spot
        p = _Piece(b, x, y, yaw)
        kitchen_run(p, w, body, top, steel, oven if runs == 0 else None, steel if runs == 0 else None, sb.rng)
        runs += 1
        # Upper cabinets, avoiding windows; backsplash tiles between.
        lo, hi = x - w / 2, x + w / 2
        if side in "WE":
            lo, hi = y - w / 2, y + w / 2
        if not any(min(hi, s1) > max(lo, s0) for s0, s1 in placer.windows.get(side, [])):
            cabinet(p, w, 0.35, 0.7, body, steel, doors=max(1, int(w / 0.6)), z0=1.5)
            p.box(0, -0.3 + 0.005, 0.92, w, 0.01, 0.58, pal.tiles(glossy=True), obstacle=False)
    if sb.chance(0.9):
        spot = placer.against_wall(0.7, 0.68, tall=True, gap=0.02)
        if spot:
            p = _Piece(b, *spot[:3])
            fridge = pal.metal() if sb.chance(0.6) else pal.laminate()
            p.box(0, 0, 0, 0.7, 0.66, sb.uniform(1.75, 2.0), fridge)
            p.box(0.28, 0.34, 1.0, 0.03, 0.03, 0.5, steel, obstacle=False)
    if (x1 - x0) * (y1 - y0) > 9:
        tw, td = sb.uniform(0.9, 1.4), sb.uniform(0.7, 0.9)
        spot = placer.anywhere(tw + 0.9, td + 0.9, wall_margin=0.35, margin=0.3,
                               yaw=float(sb.rng.integers(2)) * math.pi / 2)
        if spot:
            x, y, yaw = spot
            wood = pal.wood()
            glass = pal.glass() if sb.chance(sb.config.glass_probability * 0.4) else None
            legs = pal.metal() if glass else wood
            table(_Piece(b, x, y, yaw), tw, td, 0.75, wood, legs, glass_top=glass, round_legs=True)
            seat = pal.plastic() if sb.chance(0.5) else wood
            for side in (-1, 1):
                pos = _Piece(b, x, y, yaw)._world(sb.uniform(-0.2, 0.2), side * (td / 2 + 0.12))
                chair(_Piece(b, pos[0], pos[1], yaw + (0 if side < 0 else math.pi)), seat, pal.metal())
    sb.plants(placer, sb.n(sb.rng.integers(0, 2)))
    sb.wall_art(plan, placer, sb.n(sb.rng.integers(0, 2)))


def _furnish_corridor(sb: _Builder, plan: _RoomPlan, placer: _Placer) -> None:
    pal, b = sb.pal, sb.mesh
    x0, y0, x1, y1 = plan.inner(sb.half_t)
    long_sides = ("S", "N") if x1 - x0 > y1 - y0 else ("W", "E")
    if sb.chance(0.6):
        spot = placer.against_wall(sb.uniform(0.8, 1.2), 0.3, sides=long_sides, gap=0.02, margin=0.5)
        if spot:
            cabinet(_Piece(b, *spot[:3]), 1.0, 0.3, 0.8, pal.wood(), sb.handle)
    if sb.chance(0.5):
        spot = placer.against_wall(0.4, 0.4, sides=long_sides, margin=0.5)
        if spot:
            _Piece(b, *spot[:3]).cyl(0, 0, 0, 0.12, 0.5, pal.plastic(), segments=12)  # umbrella stand
    sb.wall_art(plan, placer, sb.n(sb.rng.integers(1, 4)))


def _furnish_hall(sb: _Builder, plan: _RoomPlan, placer: _Placer) -> None:
    pal, b = sb.pal, sb.mesh
    x0, y0, x1, y1 = plan.inner(sb.half_t)
    w, d = x1 - x0, y1 - y0
    H = plan.height
    column = pal.concrete() if sb.chance(0.5) else pal.paint()
    if w > 8.5 and d > 8.5 and sb.chance(0.75):
        spacing = sb.uniform(4.0, 6.0)
        nx, ny = max(1, int(w // spacing)), max(1, int(d // spacing))
        round_cols = sb.chance(0.5)
        for i in range(1, nx):
            for j in range(1, ny):
                cx, cy = x0 + i * w / nx, y0 + j * d / ny
                if round_cols:
                    b.cylinder((cx, cy, 0), 0.25, H, column)
                else:
                    b.box((cx, cy, H / 2), (0.45, 0.45, H), column)
                placer.reserve((cx - 0.3, cy - 0.3, cx + 0.3, cy + 0.3))
    variant = ("cafeteria", "library", "warehouse", "lobby")[int(sb.rng.integers(4))]
    if variant == "cafeteria":
        top = pal.laminate() if sb.chance(0.5) else pal.wood()
        legs, seat = pal.metal(), pal.plastic()
        for _ in range(sb.n(sb.rng.integers(4, 10))):
            tw, td = sb.uniform(1.2, 1.8), sb.uniform(0.75, 0.9)
            spot = placer.anywhere(tw + 0.3, td + 1.0, wall_margin=0.6, margin=0.9,
                                   yaw=float(sb.rng.integers(4)) * math.pi / 2 + sb.uniform(-0.1, 0.1))
            if spot is None:
                continue
            x, y, yaw = spot
            table(_Piece(b, x, y, yaw), tw, td, 0.75, top, legs, round_legs=True)
            n_side = max(1, int(tw // 0.6))
            for side in (-1, 1):
                for i in range(n_side):
                    if sb.chance(0.8):
                        pos = _Piece(b, x, y, yaw)._world(-tw / 2 + (i + 0.5) * tw / n_side, side * (td / 2 + 0.2))
                        chair(_Piece(b, pos[0], pos[1], yaw + (0 if side < 0 else math.pi) + sb.uniform(-0.3, 0.3)),
                              seat, legs)
        spot = placer.against_wall(min(4.0, w * 0.4), 0.7, gap=0.0)
        if spot:
            p = _Piece(b, *spot[:3])
            kitchen_run(p, min(4.0, w * 0.4), pal.laminate(), pal.metal(), legs, None, None, sb.rng)
    elif variant in ("library", "warehouse"):
        body = pal.wood() if variant == "library" else pal.painted_metal()
        fill = pal.books() if variant == "library" else None
        crate = pal.cardboard()
        rows_along_x = w >= d
        length = (w if rows_along_x else d) * sb.uniform(0.35, 0.55)
        depth = 0.45 if variant == "library" else 0.9
        for _ in range(sb.n(sb.rng.integers(3, 8))):
            spot = placer.anywhere(length, depth, wall_margin=1.0, margin=1.1,
                                   yaw=0.0 if rows_along_x else math.pi / 2)
            if spot is None:
                continue
            x, y, yaw = spot
            sh = sb.uniform(1.8, min(2.6, H - 0.4))
            p = _Piece(b, x, y, yaw)
            shelf(p, length, depth, sh, body, fill, boards=4 if variant == "warehouse" else None, rng=sb.rng)
            if variant == "warehouse":
                pitch = (sh - 0.02) / 4
                for lvl in range(4):
                    n_box = int(sb.rng.integers(1, max(2, int(length / 0.5))))
                    for k in range(n_box):
                        bw_ = sb.uniform(0.3, 0.6)
                        bx = -length / 2 + 0.1 + (k + 0.5) * (length - 0.2) / n_box
                        p.box(bx, 0, lvl * pitch + 0.02, min(bw_, (length - 0.2) / n_box - 0.02), depth * 0.8,
                              min(sb.uniform(0.2, 0.45), pitch - 0.05), crate)
        for _ in range(sb.n(sb.rng.integers(2, 6))):
            s = sb.uniform(0.4, 0.8)
            spot = placer.anywhere(s, s, wall_margin=0.3, margin=0.5)
            if spot:
                x, y, yaw = spot
                stack = int(sb.rng.integers(1, 4))
                for k in range(stack):
                    b.box((x, y, s * 0.8 * (k + 0.5)), (s * (1 - 0.1 * k), s * (1 - 0.1 * k), s * 0.8), crate,
                          yaw=yaw + 0.2 * k)
        if variant == "library":
            for _ in range(sb.n(sb.rng.integers(1, 4))):
                spot = placer.anywhere(2.0, 1.8, wall_margin=0.8, margin=0.8, yaw=0.0)
                if spot:
                    x, y, yaw = spot
                    table(_Piece(b, x, y, yaw), 1.8, 0.9, 0.75, body, body)
                    for side in (-1, 1):
                        pos = _Piece(b, x, y, yaw)._world(0, side * 0.65)
                        chair(_Piece(b, pos[0], pos[1], yaw + (0 if side < 0 else math.pi)), pal.fabric(), body)
    else:  # lobby
        cover = pal.leather()
        for _ in range(sb.n(sb.rng.integers(2, 6))):
            spot = placer.anywhere(2.4, 2.4, wall_margin=0.8, margin=0.9, yaw=float(sb.rng.integers(4)) * math.pi / 2)
            if spot is None:
                continue
            x, y, yaw = spot
            p = _Piece(b, x, y, yaw)
            sofa(_Piece(b, *p._world(0, -0.75), yaw), 2.0, 0.85, cover, pal.black_metal())
            glass = pal.glass() if sb.chance(sb.config.glass_probability) else None
            table(_Piece(b, *p._world(0, 0.45), yaw), 1.0, 0.6, 0.4, pal.wood(), pal.metal(), glass_top=glass)
        spot = placer.against_wall(sb.uniform(2.0, 3.5), 0.8, gap=0.6)
        if spot:
            p = _Piece(b, *spot[:3])
            reception_w = sb.uniform(2.0, 3.5)
            p.box(0, 0, 0, reception_w, 0.7, 1.1, pal.marble())
            monitor(p, 0.3, -0.1, 1.1, 0.5, pal.screen(), pal.black_metal())
        if sb.chance(sb.config.glass_probability):
            # Glass wall sections standing in the hall.
            glass, frame = pal.glass(), pal.metal()
            for _ in range(int(sb.rng.integers(1, 3))):
                length = sb.uniform(2.0, 4.0)
                spot = placer.anywhere(length, 0.1, wall_margin=1.0, margin=0.9,
                                       yaw=float(sb.rng.integers(2)) * math.pi / 2)
                if spot:
                    x, y, yaw = spot
                    p = _Piece(b, x, y, yaw)
                    gh = min(H - 0.3, 2.6)
                    p.box(0, 0, 0.05, length, 0.012, gh - 0.05, glass)
                    p.box(0, 0, 0, length, 0.06, 0.05, frame)
                    p.box(-length / 2, 0, 0, 0.05, 0.06, gh, frame)
                    p.box(length / 2, 0, 0, 0.05, 0.06, gh, frame)
    sb.plants(placer, sb.n(sb.rng.integers(2, 6)))
    sb.wall_art(plan, placer, sb.n(sb.rng.integers(1, 5)))


_FURNISH: dict[str, Callable[[_Builder, _RoomPlan, _Placer], None]] = {
    "office": _furnish_office,
    "living_room": _furnish_living,
    "bedroom": _furnish_bedroom,
    "kitchen": _furnish_kitchen,
    "corridor": _furnish_corridor,
    "hall": _furnish_hall,
}


def _room_materials(sb: _Builder, kind: str) -> tuple[Material, Material, Material]:
    pal = sb.pal
    wall = pal.paint()
    if kind == "kitchen":
        floor = pal.tiles()
    elif kind == "office":
        floor = pal.carpet() if sb.chance(0.6) else pal.concrete()
    elif kind == "hall":
        floor = [pal.concrete, pal.tiles, pal.wood_floor, pal.marble][int(sb.rng.integers(4))]()
    elif kind == "bedroom":
        floor = pal.carpet() if sb.chance(0.4) else pal.wood_floor()
    elif kind == "corridor":
        floor = pal.tiles() if sb.chance(0.5) else pal.wood_floor()
    else:
        floor = pal.wood_floor() if sb.chance(0.8) else pal.tiles()
    return wall, floor, pal.ceiling()


def _build_room(sb: _Builder, plan: _RoomPlan) -> None:
    wall, floor, ceiling = _room_materials(sb, plan.kind)
    sb.shell(plan, wall, floor, ceiling)
    sb.ceiling_lights(plan, spacing=3.2 if plan.kind != "hall" else 4.0)
    keepout, windows = sb.keepout_and_windows(plan)
    placer = _Placer(plan.inner(sb.half_t), sb.rng, keepout, windows)
    if sb.config.furniture_density > 0:
        _FURNISH[plan.kind](sb, plan, placer)


# --------------------------------------------------------------------------------------
# Families
# --------------------------------------------------------------------------------------

_SINGLE_ROOM = {
    # kind: (width range, depth range, height range)
    "office": ((5.0, 12.0), (4.0, 9.0), (2.6, 3.2)),
    "living_room": ((5.0, 11.0), (4.0, 8.0), (2.5, 3.0)),
    "bedroom": ((3.0, 5.5), (3.0, 5.0), (2.4, 2.8)),
    "kitchen": ((3.0, 6.0), (3.0, 5.0), (2.4, 2.9)),
    "hall": ((8.0, 15.0), (8.0, 15.0), (3.0, 4.5)),
}


def _single_room(sb: _Builder, kind: str) -> None:
    (wl, wh), (dl, dh), (hl, hh) = _SINGLE_ROOM[kind]
    w, d, h = sb.uniform(wl, wh), sb.uniform(dl, dh), sb.uniform(hl, hh)
    if kind == "hall" and max(w, d) < 11.0:  # one side long enough for walls far beyond 6 m
        if w >= d:
            w = sb.uniform(11.0, 15.0)
        else:
            d = sb.uniform(11.0, 15.0)
    plan = _RoomPlan(kind, (0.0, 0.0, w, d), h, exterior=set(SIDES))
    sides = list(SIDES)
    sb.rng.shuffle(sides)
    sb.add_closed_door(plan, sides[:1])
    if sb.chance(sb.config.window_probability):
        n_sides = 1 if kind in ("bedroom", "kitchen") else int(sb.rng.integers(1, 3))
        big = kind in ("hall", "office")
        sb.add_windows(plan, sides[1:1 + n_sides], max_w=3.0 if big else 2.2,
                       top=(2.2, plan.height - 0.3) if big else (1.9, 2.3), max_count=4 if big else 2)
    _build_room(sb, plan)


def _split(sb: _Builder, a: float, c: float, n_rooms: int, min_w: float = 2.8) -> list[float]:
    """Cut ``[a, c]`` into up to ``n_rooms`` pieces at least ``min_w`` wide; returns the cuts incl. ends."""
    cuts = np.sort(sb.rng.uniform(0.25, 0.75, n_rooms - 1)) * (c - a) + a if n_rooms > 1 else np.zeros(0)
    keep = [a]
    for x in list(cuts) + [c]:
        if x - keep[-1] >= min_w or x == c:
            keep.append(float(x))
    if len(keep) > 2 and keep[-1] - keep[-2] < min_w:
        keep.pop(-2)
    return keep


def _apartment(sb: _Builder) -> None:
    """Rooms on both sides of a long corridor: an open living room (6.5 m or more, with a
    wide opening onto the corridor) and a row of smaller rooms behind doors."""
    length = sb.uniform(10.0, 15.0)
    wc = sb.uniform(1.3, 1.8)
    ds, dn = sb.uniform(3.4, 5.5), sb.uniform(3.4, 5.5)
    h = sb.uniform(2.5, 2.9)
    yc0, yc1 = ds, ds + wc
    plans: list[_RoomPlan] = []
    corridor = _RoomPlan("corridor", (0.0, yc0, length, yc1), h, exterior={"W", "E"})
    living_south = sb.chance(0.5)
    for (ylo, yhi, door_side, ext) in ((0.0, yc0, "N", "S"), (yc1, yc1 + dn, "S", "N")):
        living_here = living_south == (ext == "S")
        if living_here:
            lw = max(6.5, sb.uniform(0.5, 0.7) * length)
            if sb.chance(0.5):
                keep = [0.0, lw] + _split(sb, lw, length, int(sb.rng.integers(1, 3)))[1:]
                living_index = 0
            else:
                keep = _split(sb, 0.0, length - lw, int(sb.rng.integers(1, 3))) + [length]
                living_index = len(keep) - 2
        else:
            keep = _split(sb, 0.0, length, int(sb.rng.integers(2, 4)))
            living_index = -1
        for i, (a, c) in enumerate(zip(keep[:-1], keep[1:])):
            living = i == living_index
            room = _RoomPlan("living_room" if living else "room", (a, ylo, c, yhi), h, exterior={ext})
            if a == 0.0:
                room.exterior.add("W")
            if c == length:
                room.exterior.add("E")
            dw = sb.uniform(1.6, min(3.0, c - a - 1.0)) if living else sb.uniform(0.9, 1.05)
            s0 = sb.uniform(a + 0.35, c - 0.35 - dw)
            room.openings.append(_Opening(door_side, s0, s0 + dw, 0.0, DOOR_HEIGHT, "door"))
            corridor.openings.append(_Opening("S" if door_side == "N" else "N", s0, s0 + dw, 0.0, DOOR_HEIGHT, "door"))
            plans.append(room)
    # Other rooms: the largest becomes the kitchen, the rest bedrooms or offices.
    others = sorted((p for p in plans if p.kind == "room"),
                    key=lambda p: -(p.rect[2] - p.rect[0]) * (p.rect[3] - p.rect[1]))
    for rank, plan in enumerate(others):
        plan.kind = "kitchen" if rank == 0 else ("bedroom" if sb.chance(0.7) else "office")
    for room in plans:
        if sb.chance(sb.config.window_probability):
            sb.add_windows(room, sorted(room.exterior)[:2], max_count=2)
    ends = ["W", "E"]
    sb.rng.shuffle(ends)
    sb.add_closed_door(corridor, ends[:1])  # the front door
    if sb.chance(0.6):
        sb.add_windows(corridor, ends[1:], min_w=0.6, max_w=1.0, max_count=1)
    for plan in [corridor] + plans:
        _build_room(sb, plan)


def make_scene(family: str, seed: int, config: SceneConfig | None = None) -> Scene:
    """Generate a seeded indoor scene of the given family.

    Parameters
    ----------
    family : str
        One of :data:`SCENE_FAMILIES`.
    seed : int
        Any integer; the same ``(family, seed, config)`` gives the same scene.
    config : SceneConfig, optional

    Returns
    -------
    Scene

    Raises
    ------
    ValueError
        For an unknown family.
    """
    if family not in SCENE_FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; choose one of {', '.join(SCENE_FAMILIES)}")
    config = config or SceneConfig()
    sb = _Builder(family, seed, config)
    if family == "apartment":
        _apartment(sb)
    else:
        _single_room(sb, family)
    if config.backdrop:
        lo = (min(r.rect[0] for r in sb.rooms), min(r.rect[1] for r in sb.rooms))
        hi = (max(r.rect[2] for r in sb.rooms), max(r.rect[3] for r in sb.rooms))
        sb.backdrop((lo[0], lo[1], hi[0], hi[1]))
    return sb.finish()


def box_room_scene(size=(4.0, 3.0, 2.5), boxes=(), material: Material | None = None) -> Scene:
    """A hand-built scene for tests: an empty box room plus axis-aligned boxes.

    Parameters
    ----------
    size : (3,) float
        Room width (x), depth (y) and height (z) in metres; the room spans
        ``[0, w] x [0, d] x [0, h]`` with zero-thickness walls.
    boxes : sequence of (center (3,), size (3,), Material or None)
    material : Material, optional
        Material of the room surfaces.
    """
    w, d, h = size
    mat = material or Material("wall", (0.8, 0.8, 0.8))
    b = MeshBuilder()
    corners = [(0, 0), (w, 0), (w, d), (0, d)]
    b.quad([(0, 0, 0), (w, 0, 0), (w, d, 0), (0, d, 0)], mat)
    b.quad([(0, 0, h), (0, d, h), (w, d, h), (w, 0, h)], mat)
    for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1]):
        b.quad([(ax, ay, 0), (ax, ay, h), (bx, by, h), (bx, by, 0)], mat)
    for center, bsize, bmat in boxes:
        b.box(center, bsize, bmat or mat)
    v, f, fm = b.build()
    return Scene("test", 0, v, f, fm, list(b.materials), [Light((w / 2, d / 2, h - 0.3))],
                 [Room("test", (0.0, 0.0, w, d), h)], [(0.0, 0.0, w, d)], list(b.obstacles),
                 np.array([[0.0, 0.0, 0.0], [w, d, h]]))
