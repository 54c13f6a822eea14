"""How each room kind is dressed: surface materials and furniture layouts, per kind.

:func:`_build_room` makes one planned room complete: materials, shell, ceiling lights,
then the furniture of its kind (``office``, ``living_room``, ``bedroom``, ``kitchen``,
``corridor``, ``hall``).
"""

from __future__ import annotations

import math
from typing import Callable

from pdcmap.data.scenes.builder import _Builder, _RoomPlan
from pdcmap.data.scenes.furniture import (
    bed,
    cabinet,
    chair,
    chairs_around_table,
    floor_lamp,
    kitchen_run,
    monitor,
    office_chair,
    shelf,
    sofa,
    table,
)
from pdcmap.data.scenes.mesh import _Piece
from pdcmap.data.scenes.placement import _footprint_aabb, _Placer
from pdcmap.data.scenes.types import SIDES, Material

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
            chairs_around_table(_Piece(b, x, y, yaw), tw, td / 2 + 0.15, seat, wood, per_side=max(1, int(tw // 0.6)))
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
            chairs_around_table(_Piece(b, x, y, yaw), tw, td / 2 + 0.12, seat, pal.metal, rng=sb.rng, shift=0.2)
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
            chairs_around_table(_Piece(b, x, y, yaw), tw, td / 2 + 0.2, seat, legs, per_side=max(1, int(tw // 0.6)),
                                rng=sb.rng, keep=0.8, turn=0.3)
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
                    chairs_around_table(_Piece(b, x, y, yaw), 1.8, 0.65, pal.fabric, body)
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
