"""The scene data types: materials, lights, floor footprints, rooms, settings, the scene.

A :class:`Scene` is one triangle mesh in a z-up world frame (metres) with a material per
triangle, point lights, and the 2D layout a trajectory planner needs (walkable floor
rectangles and the footprints of everything standing on the floor).

Materials carry a procedural colour texture (``pattern`` evaluated over a tileable
square of ``tile_m`` metres, see :func:`pdcmap.data.scenes.material_texture`) and the
flags the sensor model needs: ``specular`` (glossy surfaces, mirrors), ``dark``
(IR-absorbing) and ``transparent`` (glass).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCENE_FAMILIES = ("office", "living_room", "bedroom", "kitchen", "hall", "apartment")

# Side names of an axis-aligned room: the wall at y = y0 (south), y1 (north), x0 (west), x1 (east).
SIDES = ("S", "N", "W", "E")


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
