"""The held-out style's scene builder: a polygonal room shell, windows, lights, placement.

:class:`HeldoutBuilder` holds what one scene accumulates while it is generated: the
random stream, the mesh (a :class:`~pdcmap.data.scenes.MeshBuilder`), the palette, the
lights, and a 10 cm placement raster over the room polygon that furniture footprints
(any convex polygon, any yaw) are tested against. :class:`HeldoutScene` is the result:
a :class:`~pdcmap.data.scenes.Scene` that also carries the room outline, the ceiling
profile and the landmarks an orbiting camera may circle.

Lighting rules (unlike the training generator's ceiling grid of near-white lights of
intensity 0.8-1.2 plus a sun): each scene has one colour temperature between 2700 K and
6500 K for its fittings, a family-specific fitting (pendants with shades, high-bay
lamps, light panels, strips), intensities drawn per family between 0.35 and 3.5, a
daylight lamp inside each window, and sometimes one or two coloured accent lights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pdcmap.data.heldout.geometry import (
    CeilingProfile,
    ceiling_surface,
    clip_to_polygon,
    counter_clockwise,
    distance_to_edges,
    floor_surface,
    points_in_polygon,
    signed_area,
    wall_pieces,
    wall_strip,
)
from pdcmap.data.heldout.materials import HeldoutMaterial, HeldoutPalette
from pdcmap.data.scenes import Light, MeshBuilder, Room, Scene

# Colour of black-body-like light (normalised RGB) by temperature in kelvin.
_KELVIN = np.array([2700.0, 3500.0, 4500.0, 5500.0, 6500.0])
_KELVIN_RGB = np.array([[1.0, 0.80, 0.60], [1.0, 0.87, 0.73], [1.0, 0.94, 0.87], [1.0, 0.98, 0.95],
                        [0.94, 0.97, 1.0]])


def light_colour(kelvin: float) -> tuple[float, float, float]:
    """Approximate RGB (max 1) of white light of colour temperature ``kelvin``."""
    return tuple(float(np.interp(kelvin, _KELVIN, _KELVIN_RGB[:, c])) for c in range(3))


@dataclass
class HeldoutScene(Scene):
    """A scene of the held-out style.

    Attributes (beyond :class:`~pdcmap.data.scenes.Scene`'s)
    ----------
    outline : ndarray, (K, 2)
        The room polygon (counter-clockwise, metres): the floor a camera may move over.
        (``walkable`` is empty: the training planner's rectangles do not apply.)
    ceiling : CeilingProfile
    landmarks : ndarray, (N, 3)
        Points worth circling (tables, tanks, plinths, columns), for orbit trajectories.
    style : str
        ``"heldout"``.
    """

    outline: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ceiling: CeilingProfile | None = None
    landmarks: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    style: str = "heldout"

    def summary(self) -> dict:
        d = super().summary()
        d["style"] = self.style
        d["outline"] = [[round(float(x), 4) for x in p] for p in self.outline]
        if self.ceiling is not None:
            d["ceiling"] = {"kind": self.ceiling.kind, "min_height": round(self.ceiling.min_height(), 4),
                            "max_height": round(self.ceiling.max_height(), 4)}
        return d


@dataclass
class Window:
    """A window in edge ``edge`` of the outline: ``[s0, s1]`` metres along it, ``[z0, z1]`` high."""

    edge: int
    s0: float
    s1: float
    z0: float
    z1: float


class HeldoutBuilder:
    """State shared while generating one held-out scene.

    Parameters
    ----------
    family : str
    seed : int
    rng : numpy.random.Generator
        The scene's random stream.
    furniture_density : float
        Multiplies furniture counts.
    segments : int
        Facets of round things.
    """

    def __init__(self, family: str, seed: int, rng: np.random.Generator, furniture_density: float = 1.0,
                 segments: int = 20):
        self.family = family
        self.seed = int(seed)
        self.rng = rng
        self.density = float(furniture_density)
        self.segments = int(segments)
        self.mesh = MeshBuilder(segments)
        self.pal = HeldoutPalette(rng)
        self.lights: list[Light] = []
        self.landmarks: list[tuple[float, float, float]] = []
        self.outline = np.zeros((0, 2))
        self.profile: CeilingProfile | None = None
        self.kelvin = float(rng.uniform(2700.0, 6500.0))
        self._cell = 0.1
        self._lo = np.zeros(2)
        self._inside = np.zeros((0, 0), bool)
        self._taken = np.zeros((0, 0), bool)
        self._canyons: list[np.ndarray] = []
        self._window_glass: HeldoutMaterial | None = None
        self._window_frame: HeldoutMaterial | None = None

    # ---- random helpers ------------------------------------------------------------------

    def u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, max(lo, hi)))

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def count(self, lo: int, hi: int) -> int:
        """A furniture count in ``[lo, hi]`` scaled by the density."""
        return int(round(int(self.rng.integers(lo, hi + 1)) * self.density))

    # ---- the room ------------------------------------------------------------------------

    def plan(self, outline: np.ndarray, profile: CeilingProfile) -> None:
        """Fix the room polygon (made counter-clockwise) and its ceiling."""
        self.outline = counter_clockwise(outline)
        self.profile = profile

    def room(self, wall: HeldoutMaterial, floor: HeldoutMaterial, ceiling: HeldoutMaterial,
             windows: list[Window] = (), wall_margin: float = 0.25,
             edge_materials: dict[int, HeldoutMaterial] | None = None) -> None:
        """Floor, ceiling and walls of the planned room, windows cut into the walls.

        ``wall_margin`` keeps furniture that far from the walls (placement raster).
        """
        profile = self.profile
        b = self.mesh
        floor_surface(b, self.outline, floor)
        ceiling_surface(b, self.outline, profile, ceiling)
        k = len(self.outline)
        by_edge: dict[int, list[Window]] = {}
        for w in windows:
            by_edge.setdefault(w.edge % k, []).append(w)
        canyons = {}
        for e in sorted(by_edge):
            canyon = self._fit_canyon(self.outline[e], self.outline[(e + 1) % k], by_edge[e])
            if canyon is None:
                del by_edge[e]  # no room for an outdoor view behind this wall: no windows
            else:
                canyons[e] = canyon
        for e in range(k):
            a, c = self.outline[e], self.outline[(e + 1) % k]
            mat = (edge_materials or {}).get(e, wall)
            cut: list[Window] = []
            for s0, s1, h0, h1 in wall_pieces(a, c, profile):
                inside = [w for w in by_edge.get(e, []) if w.s0 >= s0 + 0.05 and w.s1 <= s1 - 0.05
                          and w.z1 < min(h0, h1) - 0.1]
                cursor = s0
                for w in sorted(inside, key=lambda w: w.s0):
                    top = (h0 + (h1 - h0) * (cursor - s0) / (s1 - s0), h0 + (h1 - h0) * (w.s0 - s0) / (s1 - s0))
                    wall_strip(b, a, c, cursor, w.s0, (0, 0), top, mat)
                    t0 = h0 + (h1 - h0) * (w.s0 - s0) / (s1 - s0)
                    t1 = h0 + (h1 - h0) * (w.s1 - s0) / (s1 - s0)
                    wall_strip(b, a, c, w.s0, w.s1, (0, 0), (w.z0, w.z0), mat)
                    wall_strip(b, a, c, w.s0, w.s1, (w.z1, w.z1), (t0, t1), mat)
                    cursor = w.s1
                    cut.append(w)
                top = (h0 + (h1 - h0) * (cursor - s0) / (s1 - s0), h1)
                wall_strip(b, a, c, cursor, s1, (0, 0), top, mat)
            if cut:
                self._windows(a, c, cut, canyons[e])
        self._raster(wall_margin)

    def _fit_canyon(self, a: np.ndarray, c: np.ndarray, wins: list[Window]):
        """The footprint ``(q0, q1, r1, r0)`` of the street canyon behind a wall's windows,
        as deep (9-22 m) and wide as fits without overlapping the room or another canyon
        (None if not even a 1 m deep light well fits)."""
        e = (c - a) / np.linalg.norm(c - a)
        n_out = np.array([e[1], -e[0]])  # outward normal of a counter-clockwise outline
        lo_s, hi_s = min(w.s0 for w in wins), max(w.s1 for w in wins)
        depth, side = self.u(9.0, 22.0), self.u(2.0, 6.0)
        while depth >= 1.0:
            q0, q1 = a + e * (lo_s - side) + n_out * 0.05, a + e * (hi_s + side) + n_out * 0.05
            rect = np.array([q0, q1, q1 + n_out * depth, q0 + n_out * depth])
            overlap = sum(abs(signed_area(p)) for p in clip_to_polygon(rect, self.outline))
            for other in self._canyons:
                overlap += sum(abs(signed_area(p)) for p in clip_to_polygon(rect, other))
            if overlap < 1e-6:
                self._canyons.append(rect)
                return rect, lo_s - side, hi_s + side
            depth, side = depth * 0.75, max(side * 0.6, 0.1)
        return None

    def _windows(self, a: np.ndarray, c: np.ndarray, wins: list[Window], canyon) -> None:
        """Glass, frames and the outdoor view of the windows of one wall: a street canyon
        behind the wall, closed on every side but the openings."""
        b = self.mesh
        e = (c - a) / np.linalg.norm(c - a)
        n_out = np.array([e[1], -e[0]])  # outward normal of a counter-clockwise outline
        yaw = math.atan2(e[1], e[0])
        if self._window_glass is None:
            self._window_glass, self._window_frame = self.pal.glass(), self.pal.black_steel()
        glass, frame = self._window_glass, self._window_frame
        wins = sorted(wins, key=lambda w: w.s0)
        for w in wins:
            p0, p1 = a + e * w.s0, a + e * w.s1
            g0, g1 = p0 + n_out * 0.04, p1 + n_out * 0.04
            b.quad([(g0[0], g0[1], w.z0), (g1[0], g1[1], w.z0), (g1[0], g1[1], w.z1), (g0[0], g0[1], w.z1)], glass)
            # Frame: sill, head, jambs and mullions every ~1.2 m, thin steel sections.
            width = w.s1 - w.s0
            n_bays = max(1, int(round(width / 1.2)))
            for k in range(n_bays + 1):
                pk = p0 + e * (width * k / n_bays) + n_out * 0.03
                b.box((pk[0], pk[1], 0.5 * (w.z0 + w.z1)), (0.05, 0.06, w.z1 - w.z0), frame, yaw=yaw, obstacle=False)
            pm = 0.5 * (p0 + p1) + n_out * 0.03
            for z in (w.z0, w.z1):
                b.box((pm[0], pm[1], z), (width + 0.05, 0.07, 0.05), frame, yaw=yaw, obstacle=False)
            # Daylight: a cool lamp just inside the window.
            pin = 0.5 * (p0 + p1) - n_out * 0.8
            self.lights.append(Light((float(pin[0]), float(pin[1]), float(0.5 * (w.z0 + w.z1) + 0.3)),
                                     self.u(0.8, 1.8), light_colour(self.u(5800.0, 7500.0))))
        # The canyon fitted by _fit_canyon.
        (q0, q1, r1, r0), s_lo, s_hi = canyon
        z_top = max(w.z1 for w in wins)
        zg, zt = -self.u(0.3, 3.0), z_top + self.u(4.0, 14.0)
        facade, paving, sky = self.pal.exterior(), self.pal.paving(), self.pal.sky()
        quad = b.quad
        quad([(q0[0], q0[1], zg), (q1[0], q1[1], zg), (r1[0], r1[1], zg), (r0[0], r0[1], zg)], paving)
        quad([(r0[0], r0[1], zg), (r1[0], r1[1], zg), (r1[0], r1[1], zt), (r0[0], r0[1], zt)], facade)
        quad([(q0[0], q0[1], zg), (r0[0], r0[1], zg), (r0[0], r0[1], zt), (q0[0], q0[1], zt)], facade)
        quad([(q1[0], q1[1], zg), (r1[0], r1[1], zg), (r1[0], r1[1], zt), (q1[0], q1[1], zt)], facade)
        quad([(q0[0], q0[1], zt), (q1[0], q1[1], zt), (r1[0], r1[1], zt), (r0[0], r0[1], zt)], sky)
        # The back of the wall (seen from outside) closes the canyon around the openings.
        base = a + n_out * 0.05
        cursor = s_lo
        for w in wins:
            for s0, s1, z0, z1 in ((cursor, w.s0, zg, zt), (w.s0, w.s1, zg, w.z0), (w.s0, w.s1, w.z1, zt)):
                wall_strip(b, base, base + e, s0, s1, (z0, z0), (z1, z1), facade)
            cursor = w.s1
        wall_strip(b, base, base + e, cursor, s_hi, (zg, zg), (zt, zt), facade)

    def wall_edges(self, min_length: float = 0.0) -> list[int]:
        """Indices of outline edges at least ``min_length`` long."""
        k = len(self.outline)
        return [e for e in range(k) if np.linalg.norm(self.outline[(e + 1) % k] - self.outline[e]) >= min_length]

    def edge(self, e: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Start point, unit direction and length of outline edge ``e``."""
        k = len(self.outline)
        a, c = self.outline[e % k], self.outline[(e + 1) % k]
        length = float(np.linalg.norm(c - a))
        return a, (c - a) / length, length

    def ceiling_at(self, xy) -> float:
        return float(self.profile.height(np.asarray(xy, dtype=np.float64).reshape(1, 2))[0])

    # ---- placement -----------------------------------------------------------------------

    def _raster(self, wall_margin: float) -> None:
        lo = self.outline.min(axis=0)
        hi = self.outline.max(axis=0)
        shape = np.ceil((hi - lo) / self._cell).astype(int) + 1
        xs = lo[0] + (np.arange(shape[0]) + 0.5) * self._cell
        ys = lo[1] + (np.arange(shape[1]) + 0.5) * self._cell
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        inside = points_in_polygon(self.outline, pts)
        inside[inside] = distance_to_edges(self.outline, pts[inside]) >= wall_margin
        self._lo = lo
        self._inside = inside.reshape(shape)
        self._taken = np.zeros(tuple(shape), bool)
        self._centres = pts.reshape(tuple(shape) + (2,))

    def _cells(self, footprint: np.ndarray, margin: float) -> np.ndarray:
        """Raster cells (as a boolean mask) within ``margin`` of a convex footprint."""
        f = counter_clockwise(footprint)
        lo = np.floor((f.min(axis=0) - margin - self._lo) / self._cell).astype(int) - 1
        hi = np.ceil((f.max(axis=0) + margin - self._lo) / self._cell).astype(int) + 1
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, self._inside.shape)
        mask = np.zeros(self._inside.shape, bool)
        if np.any(hi <= lo):
            return mask
        c = self._centres[lo[0]:hi[0], lo[1]:hi[1]].reshape(-1, 2)
        ok = np.ones(len(c), bool)
        nxt = np.roll(f, -1, axis=0)
        for (ax, ay), (bx, by) in zip(f, nxt):
            ex, ey = bx - ax, by - ay
            length = math.hypot(ex, ey)
            if length > 1e-12:
                ok &= ((c[:, 0] - ax) * ey - (c[:, 1] - ay) * ex) / length <= margin
        mask[lo[0]:hi[0], lo[1]:hi[1]] = ok.reshape(hi[0] - lo[0], hi[1] - lo[1])
        return mask

    def fits(self, footprint: np.ndarray, margin: float = 0.3) -> bool:
        """Whether a convex footprint lies inside the room (off the walls) and clear of
        everything placed, with ``margin`` metres around it."""
        core = self._cells(footprint, 0.0)
        if not core.any() or not np.all(self._inside[core]):
            return False
        return not np.any(self._taken & self._cells(footprint, margin))

    def claim(self, footprint: np.ndarray) -> None:
        """Mark a footprint as taken."""
        self._taken |= self._cells(footprint, 0.0)

    def try_place(self, footprint_at, margin: float = 0.3, tries: int = 40, near_wall: float | None = None):
        """Rejection sampling of a spot: ``footprint_at(x, y, yaw)`` gives the footprint.

        With ``near_wall`` the piece stands that far from a random wall (back to it,
        yaw along the wall); otherwise anywhere with a random yaw. Returns ``(x, y, yaw)``
        (claimed) or None.
        """
        edges = self.wall_edges(1.5)
        lengths = np.array([self.edge(e)[2] for e in edges])
        for _ in range(tries):
            if near_wall is not None and len(edges):
                e = edges[int(self.rng.choice(len(edges), p=lengths / lengths.sum()))]
                a, d, length = self.edge(e)
                s = self.u(0.6, length - 0.6)
                inward = np.array([-d[1], d[0]])
                x, y = a + d * s + inward * near_wall
                yaw = math.atan2(d[1], d[0])
            else:
                idx = np.argwhere(self._inside & ~self._taken)
                if len(idx) == 0:
                    return None
                i, j = idx[int(self.rng.integers(len(idx)))]
                x, y = self._centres[i, j]
                yaw = self.u(-math.pi, math.pi)
            fp = footprint_at(float(x), float(y), float(yaw))
            if self.fits(fp, margin):
                self.claim(fp)
                return float(x), float(y), float(yaw)
        return None

    def free_share(self) -> float:
        """Share of the room's placement cells not taken."""
        return float((self._inside & ~self._taken).sum() / max(self._inside.sum(), 1))

    # ---- lights --------------------------------------------------------------------------

    def light_positions(self, spacing: float, jitter: float = 0.25, margin: float = 0.8) -> list[np.ndarray]:
        """Points on a jittered triangular lattice (rotated at random) inside the room."""
        lo, hi = self.outline.min(axis=0) - spacing, self.outline.max(axis=0) + spacing
        ang = self.u(0, math.pi)
        c, s = math.cos(ang), math.sin(ang)
        R = np.array([[c, -s], [s, c]])
        centre = 0.5 * (lo + hi)
        span = float(np.max(hi - lo))
        out = []
        rows = np.arange(-span, span, spacing * math.sqrt(3) / 2)
        for ri, yv in enumerate(rows):
            for xv in np.arange(-span, span, spacing) + (spacing / 2 if ri % 2 else 0):
                p = centre + R @ np.array([xv, yv]) + self.rng.uniform(-jitter, jitter, 2) * spacing
                if points_in_polygon(self.outline, p[None])[0] and distance_to_edges(self.outline, p[None])[0] > margin:
                    out.append(p)
        if not out:
            out = [self.outline.mean(axis=0)]
        return out

    def add_light(self, position, intensity: float, colour=None) -> None:
        self.lights.append(Light(tuple(float(x) for x in position), float(intensity),
                                 colour if colour is not None else light_colour(self.kelvin)))

    def accent_lights(self, probability: float = 0.35) -> None:
        """Zero to two coloured accent lights low on the walls."""
        hues = [(0.2, 0.6, 1.0), (1.0, 0.35, 0.6), (0.4, 1.0, 0.7), (1.0, 0.6, 0.2)]
        for _ in range(2):
            if not self.chance(probability):
                continue
            e = self.wall_edges(1.0)[int(self.rng.integers(len(self.wall_edges(1.0))))]
            a, d, length = self.edge(e)
            p = a + d * self.u(0.3, length - 0.3) + np.array([-d[1], d[0]]) * 0.4
            z = self.u(0.4, min(2.5, self.ceiling_at(p) - 0.3))
            self.add_light((p[0], p[1], z), self.u(0.3, 0.8), hues[int(self.rng.integers(len(hues)))])

    # ---- finish --------------------------------------------------------------------------

    def finish(self) -> HeldoutScene:
        v, f, fm = self.mesh.build()
        lo = self.outline.min(axis=0)
        hi = self.outline.max(axis=0)
        top = self.profile.max_height()
        rect = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        return HeldoutScene(
            family=self.family, seed=self.seed, vertices=v, faces=f, face_material=fm,
            materials=list(self.mesh.materials), lights=list(self.lights),
            rooms=[Room(self.family, rect, top)], walkable=[], obstacles=list(self.mesh.obstacles),
            bounds=np.array([[lo[0], lo[1], 0.0], [hi[0], hi[1], top]]),
            outline=self.outline.copy(), ceiling=self.profile,
            landmarks=np.array(self.landmarks, dtype=np.float64).reshape(-1, 3),
        )


def footprint_rect(x: float, y: float, yaw: float, w: float, d: float) -> np.ndarray:
    """Corners (4, 2) of a ``w`` x ``d`` rectangle centred at ``(x, y)``, turned by ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    pts = np.array([[-w / 2, -d / 2], [w / 2, -d / 2], [w / 2, d / 2], [-w / 2, d / 2]])
    return pts @ np.array([[c, s], [-s, c]]) + (x, y)


def footprint_circle(x: float, y: float, r: float, sides: int = 12) -> np.ndarray:
    """A polygon (sides, 2) enclosing the circle of radius ``r`` about ``(x, y)``."""
    a = np.arange(sides) * 2 * math.pi / sides
    rr = r / math.cos(math.pi / sides)
    return np.column_stack([x + rr * np.cos(a), y + rr * np.sin(a)])


__all__ = ["HeldoutBuilder", "HeldoutScene", "Window", "footprint_rect", "footprint_circle", "light_colour"]
