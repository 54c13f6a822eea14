"""Scene families: the room layout of each family, and the scene generator.

:func:`make_scene` builds a seeded scene of one of
:data:`~pdcmap.data.scenes.types.SCENE_FAMILIES`: a single room of the family's kind, or
an apartment (rooms on both sides of a corridor). :func:`box_room_scene` is a
hand-built box room for tests.

Room sizes follow DESIGN.md §1.2: 3-15 m per side, 2.4-3.5 m high (halls up to 4.5 m),
so that in halls, corridors and large living rooms the far walls lie beyond the sensor's
6 m range.
"""

from __future__ import annotations

import numpy as np

from pdcmap.data.scenes.builder import DOOR_HEIGHT, _Builder, _Opening, _RoomPlan
from pdcmap.data.scenes.furnishing import _build_room
from pdcmap.data.scenes.mesh import MeshBuilder
from pdcmap.data.scenes.types import SCENE_FAMILIES, SIDES, Light, Material, Room, Scene, SceneConfig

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
