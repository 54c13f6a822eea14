"""The scene builder: room shells (walls with doors and windows, floor, ceiling), lights.

:class:`_Builder` holds the state shared while one scene is generated (its random
stream, mesh, palette, lights, rooms and walkable floor) and builds the shell of each
planned room (:class:`_RoomPlan` with its :class:`_Opening` list), the shared
decorations (plants, wall art, rugs) and the outdoor backdrop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pdcmap.data.scenes.furniture import plant
from pdcmap.data.scenes.materials import Palette
from pdcmap.data.scenes.mesh import MeshBuilder, _Piece
from pdcmap.data.scenes.placement import _SIDE_YAW, _Placer
from pdcmap.data.scenes.types import SCENE_FAMILIES, SIDES, Light, Material, Room, Scene, SceneConfig

DOOR_HEIGHT = 2.05


@dataclass
class _Opening:
    """A door or window in one wall: ``[s0, s1]`` along the wall, ``[z0, z1]`` above the floor (m)."""

    side: str
    s0: float
    s1: float
    z0: float
    z1: float
    kind: str  # "door", "closed_door", "window"


@dataclass
class _RoomPlan:
    """A room before it is built: kind, wall centre-line ``rect``, height, openings, exterior sides."""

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
