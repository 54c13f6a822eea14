"""Furniture and fittings of the held-out style, from its own primitives and proportions.

Each function adds one piece at ``(x, y)`` turned by ``yaw`` (radians; the piece's
front faces local +y) through :class:`Local`, and returns nothing. Dimensions are
metres. Unlike the training generator's rectangular tables, four-legged chairs, book
shelves and sofas, these are round pedestal tables with stools, slab benches, stacked
crates, cylindrical tanks on legs, drum clusters, pallet racks, free-standing partitions,
cone-shaped plants, plinths with sculptures, glass vitrines, counters over polygonal
footprints, platforms with steps and rails, and light fittings with shades.
"""

from __future__ import annotations

import math

import numpy as np

from pdcmap.data.heldout.geometry import dome, frustum, prism, regular_polygon
from pdcmap.data.heldout.materials import HeldoutMaterial
from pdcmap.data.scenes import MeshBuilder, Obstacle


class Local:
    """Primitives in a piece's local frame (x along its width, y towards its front, z up)."""

    def __init__(self, b: MeshBuilder, x: float, y: float, yaw: float, z0: float = 0.0):
        self.b = b
        self.o = np.array([x, y], dtype=np.float64)
        self.yaw = float(yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        self.R = np.array([[c, -s], [s, c]])
        self.z0 = float(z0)

    def at(self, lx: float, ly: float) -> np.ndarray:
        return self.o + self.R @ np.array([lx, ly])

    def box(self, lx, ly, z, sx, sy, sz, mat, obstacle=True, dyaw=0.0) -> None:
        p = self.at(lx, ly)
        self.b.box((p[0], p[1], self.z0 + z + sz / 2), (sx, sy, sz), mat, yaw=self.yaw + dyaw, obstacle=obstacle)

    def cyl(self, lx, ly, z, r, h, mat, obstacle=True, segments=16) -> None:
        p = self.at(lx, ly)
        self.b.cylinder((p[0], p[1], self.z0 + z), r, h, mat, obstacle=obstacle, segments=segments)

    def cone(self, lx, ly, z, r0, r1, h, mat, obstacle=True, segments=16) -> None:
        p = self.at(lx, ly)
        frustum(self.b, (p[0], p[1], self.z0 + z), r0, r1, h, mat, segments, obstacle=obstacle)


def round_table(b, x, y, r, top: HeldoutMaterial, base: HeldoutMaterial, h=0.74, stools: int = 0,
                seat: HeldoutMaterial | None = None, rng=None) -> None:
    """A pedestal table with a round top and optional stools around it."""
    p = Local(b, x, y, 0.0)
    p.cone(0, 0, 0, 0.28 * r + 0.12, 0.05, 0.06, base, segments=16)
    p.cyl(0, 0, 0.06, 0.04, h - 0.09, base, segments=10)
    p.cyl(0, 0, h - 0.03, r, 0.03, top, segments=28)
    phase = float(rng.uniform(0, 2 * math.pi)) if rng is not None else 0.0
    for k in range(stools):
        a = phase + 2 * math.pi * k / stools
        sx, sy = x + (r + 0.3) * math.cos(a), y + (r + 0.3) * math.sin(a)
        stool(b, sx, sy, seat or top, base, h=0.46 if h < 0.9 else 0.74)


def stool(b, x, y, seat, frame, h=0.46) -> None:
    p = Local(b, x, y, 0.0)
    p.cone(0, 0, 0, 0.2, 0.14, h - 0.05, frame, segments=12)
    p.cyl(0, 0, h - 0.05, 0.19, 0.05, seat, segments=16)


def bench(b, x, y, yaw, length, seat: HeldoutMaterial, legs: HeldoutMaterial, depth=0.4, h=0.45) -> None:
    """A slab bench on two slab legs (no back)."""
    p = Local(b, x, y, yaw)
    p.box(0, 0, h - 0.06, length, depth, 0.06, seat)
    for sx in (-1, 1):
        p.box(sx * (length / 2 - 0.15), 0, 0, 0.06, depth * 0.9, h - 0.06, legs)


def crate_stack(b, x, y, yaw, mats: list[HeldoutMaterial], rng, max_layers: int = 4) -> float:
    """Crates stacked in layers, each turned a little; returns the stack height."""
    z = 0.0
    w = float(rng.uniform(0.6, 1.2))
    d = float(rng.uniform(0.5, 1.0))
    for _layer in range(int(rng.integers(1, max_layers + 1))):
        h = float(rng.uniform(0.3, 0.7))
        n = 1 if w < 0.8 else int(rng.integers(1, 3))
        for k in range(n):
            cw = w / n - 0.02
            lx = -w / 2 + (k + 0.5) * w / n
            p = Local(b, x, y, yaw)
            p.box(lx + float(rng.uniform(-0.03, 0.03)), float(rng.uniform(-0.03, 0.03)), z, cw, d, h,
                  mats[int(rng.integers(len(mats)))], dyaw=float(rng.uniform(-0.08, 0.08)))
        z += h
        w *= float(rng.uniform(0.7, 1.0))
        d *= float(rng.uniform(0.75, 1.0))
    return z


def tank(b, x, y, r, h, body: HeldoutMaterial, legs: HeldoutMaterial, on_legs: bool = True, segments=24) -> float:
    """A vertical cylindrical tank with a domed head, on legs or a plinth; returns its height."""
    p = Local(b, x, y, 0.0)
    z = 0.0
    if on_legs:
        leg_h = 0.45
        for k in range(4):
            a = math.pi / 4 + k * math.pi / 2
            p.box(0.8 * r * math.cos(a), 0.8 * r * math.sin(a), 0, 0.1, 0.1, leg_h, legs)
        z = leg_h
        p.cone(0, 0, z - 0.15, r * 0.3, r, 0.15, body, segments=segments)
    else:
        p.cyl(0, 0, 0, r * 1.08, 0.2, legs, segments=segments)
        z = 0.2
    p.cyl(0, 0, z, r, h, body, segments=segments)
    dome(b, (x, y, z + h), r, 0.35 * r, body, segments=segments)
    # A ladder up the side.
    lx = r + 0.08
    p.box(lx, -0.2, 0, 0.04, 0.04, z + h, legs)
    p.box(lx, 0.2, 0, 0.04, 0.04, z + h, legs)
    for zz in np.arange(0.3, z + h, 0.3):
        p.box(lx, 0, float(zz), 0.03, 0.4, 0.025, legs, obstacle=False)
    return z + h + 0.35 * r


def drums(b, x, y, mats: list[HeldoutMaterial], rng) -> None:
    """A cluster of two to six oil drums."""
    n = int(rng.integers(2, 7))
    cols = int(math.ceil(math.sqrt(n)))
    for k in range(n):
        i, j = divmod(k, cols)
        Local(b, x + (j - (cols - 1) / 2) * 0.62, y + (i - (cols - 1) / 2) * 0.62, 0.0).cyl(
            0, 0, 0, 0.29, 0.88, mats[int(rng.integers(len(mats)))], segments=16)


def rack(b, x, y, yaw, length, depth, h, frame: HeldoutMaterial, deck: HeldoutMaterial,
         goods: list[HeldoutMaterial], rng) -> None:
    """A pallet rack: uprights every ~2.4 m, beams at 2-3 levels, boxes on the decks."""
    p = Local(b, x, y, yaw)
    # The whole rack is in the way (not only its uprights): nothing drives under the decks.
    corners = np.array([[-length / 2, -depth / 2], [length / 2, -depth / 2], [length / 2, depth / 2],
                        [-length / 2, depth / 2]])
    b.obstacles.append(Obstacle(np.array([p.at(*c) for c in corners]), 0.0, h))
    bays = max(1, int(round(length / 2.4)))
    levels = np.linspace(0.15, h - 0.2, int(rng.integers(2, 4)))
    for k in range(bays + 1):
        lx = -length / 2 + k * length / bays
        for sy in (-1, 1):
            p.box(lx, sy * (depth / 2 - 0.04), 0, 0.08, 0.08, h, frame)
    for z in levels:
        for sy in (-1, 1):
            p.box(0, sy * (depth / 2 - 0.04), float(z), length, 0.06, 0.1, frame, obstacle=False)
        p.box(0, 0, float(z) + 0.1, length, depth - 0.1, 0.03, deck, obstacle=False)
        for k in range(bays):
            if rng.random() < 0.75:
                lx = -length / 2 + (k + 0.5) * length / bays
                bw, bd = float(rng.uniform(0.8, 2.0)), float(rng.uniform(0.5, depth - 0.15))
                bh = float(rng.uniform(0.3, min(0.9, (h - 0.2) / len(levels) - 0.2)))
                p.box(lx, 0, float(z) + 0.13, bw, bd, max(bh, 0.15), goods[int(rng.integers(len(goods)))],
                      obstacle=False)


def partition(b, x, y, yaw, length, h, panel: HeldoutMaterial, feet: HeldoutMaterial, thickness=0.05,
              gap=0.08) -> None:
    """A free-standing screen on two feet, ``gap`` above the floor."""
    p = Local(b, x, y, yaw)
    p.box(0, 0, gap, length, thickness, h - gap, panel)
    for sx in (-1, 1):
        p.box(sx * (length / 2 - 0.1), 0, 0, 0.06, 0.45, gap + 0.02, feet)


def cone_plant(b, x, y, pot: HeldoutMaterial, leaves: HeldoutMaterial, h: float, rng, trunk=None) -> None:
    """A potted plant as stacked cones (a conifer in a planter), ``h`` tall."""
    p = Local(b, x, y, 0.0)
    pr = float(np.clip(0.12 * h + 0.1, 0.18, 0.6))
    ph = float(np.clip(0.25 * h, 0.3, 0.7))
    p.cone(0, 0, 0, pr * 0.8, pr, ph, pot, segments=14)
    z = ph
    if trunk is not None and h > 1.8:
        p.cyl(0, 0, z, 0.05, 0.35 * h, trunk, segments=8, obstacle=False)
        z += 0.3 * h
    layers = int(rng.integers(1, 4))
    rest = h - z
    for k in range(layers):
        r = pr * float(rng.uniform(1.1, 1.6)) * (1 - 0.25 * k)
        ch = rest / layers * 1.5
        p.cone(0, 0, z + k * rest / layers * 0.7, r, 0.0, ch, leaves, segments=12)


def plinth(b, x, y, yaw, base: HeldoutMaterial, art: HeldoutMaterial, rng) -> None:
    """A plinth with a sculpture: a stack of turned blocks, a cone, or a sphere-like pair of domes."""
    p = Local(b, x, y, yaw)
    w = float(rng.uniform(0.4, 0.8))
    h = float(rng.uniform(0.7, 1.1))
    if rng.random() < 0.5:
        p.box(0, 0, 0, w, w, h, base)
    else:
        p.cyl(0, 0, 0, w / 2, h, base, segments=20)
    kind = int(rng.integers(3))
    if kind == 0:
        z = h
        for _ in range(int(rng.integers(2, 5))):
            s = float(rng.uniform(0.12, 0.3))
            p.box(float(rng.uniform(-0.05, 0.05)), 0, z, s, s, s * 0.8, art, obstacle=False,
                  dyaw=float(rng.uniform(0, 1.5)))
            z += s * 0.8
    elif kind == 1:
        p.cone(0, 0, h, w * 0.35, 0.0, float(rng.uniform(0.4, 0.9)), art, obstacle=False)
    else:
        r = w * 0.35
        c = p.at(0, 0)
        frustum(b, (c[0], c[1], h), r * 0.2, r, r * 0.5, art, 16, obstacle=False)
        dome(b, (c[0], c[1], h + r * 0.5), r, r, art, 16)


def vitrine(b, x, y, yaw, w, d, base: HeldoutMaterial, glass: HeldoutMaterial, item: HeldoutMaterial) -> None:
    """A display case: a solid base, a glass box on it, an object inside."""
    p = Local(b, x, y, yaw)
    p.box(0, 0, 0, w, d, 0.85, base)
    p.box(0, 0, 0.85, w, d, 0.55, glass, obstacle=False)
    p.cone(0, 0, 0.85, min(w, d) * 0.2, 0.0, 0.35, item, obstacle=False, segments=10)


def counter(b, x, y, yaw, sides: int, radius: float, body: HeldoutMaterial, top: HeldoutMaterial,
            stretch: float = 1.0, h: float = 1.05) -> None:
    """A counter or kiosk over a regular polygon footprint stretched along local x."""
    fp = regular_polygon((0.0, 0.0), radius, sides, phase=math.pi / sides)
    fp[:, 0] *= stretch
    c, s = math.cos(yaw), math.sin(yaw)
    world = fp @ np.array([[c, s], [-s, c]]) + (x, y)
    prism(b, world, 0.0, h - 0.04, body)
    over = fp * (1 + 0.08 / max(radius, 0.3))
    prism(b, over @ np.array([[c, s], [-s, c]]) + (x, y), h - 0.04, h, top, obstacle=False)


def desk_row(b, x, y, yaw, n: int, top: HeldoutMaterial, frame: HeldoutMaterial, screen: HeldoutMaterial,
             w=1.6, d=0.8) -> tuple[float, float]:
    """Back-to-back bench desks (``n`` per side) with a felt screen along the spine;
    returns the footprint size ``(length, depth)``."""
    p = Local(b, x, y, yaw)
    length = n * w
    for side in (-1, 1):
        ly = side * d / 2
        p.box(0, ly, 0.72, length, d, 0.03, top)
        for k in range(n + 1):
            p.box(-length / 2 + k * w, ly, 0, 0.05, d - 0.1, 0.72, frame)
        for k in range(n):
            if side == 1 or k % 2 == 0:
                monitor_x = -length / 2 + (k + 0.5) * w
                p.box(monitor_x, ly - side * 0.25, 0.75, 0.55, 0.03, 0.35, frame, obstacle=False)
    p.box(0, 0, 0.75, length, 0.04, 0.45, screen, obstacle=False)
    return length, 2 * d


def workbench(b, x, y, yaw, length, top: HeldoutMaterial, frame: HeldoutMaterial, board: HeldoutMaterial) -> None:
    """A heavy bench with a lower shelf and a tool board at the back."""
    p = Local(b, x, y, yaw)
    d = 0.75
    p.box(0, 0, 0.86, length, d, 0.06, top)
    for sx in (-1, 1):
        for sy in (-1, 1):
            p.box(sx * (length / 2 - 0.05), sy * (d / 2 - 0.05), 0, 0.07, 0.07, 0.86, frame)
    p.box(0, 0, 0.15, length - 0.1, d - 0.1, 0.03, frame, obstacle=False)
    p.box(0, -d / 2 + 0.02, 0.92, length, 0.03, 0.8, board, obstacle=False)


def lounge_block(b, x, y, yaw, w, cover: HeldoutMaterial, base: HeldoutMaterial) -> None:
    """A modular low seat: a plinth, a thick cushion, a low back block."""
    p = Local(b, x, y, yaw)
    d = 0.85
    p.box(0, 0, 0, w, d, 0.12, base)
    p.box(0, 0.05, 0.12, w - 0.04, d - 0.1, 0.22, cover)
    p.box(0, -d / 2 + 0.12, 0.12, w, 0.24, 0.5, cover)


def platform(b, x, y, yaw, w, d, h, deck: HeldoutMaterial, rail: HeldoutMaterial, glass: HeldoutMaterial | None,
             steps_side: int = 1) -> None:
    """A raised platform (a stage or a mezzanine-less deck) with steps and a rail."""
    p = Local(b, x, y, yaw)
    p.box(0, 0, 0, w, d, h, deck)
    n = max(1, int(math.ceil(h / 0.17)))
    rise, tread = h / n, 0.3
    sw = min(1.4, w * 0.4)
    for k in range(n):
        # Step k sits in front of the platform's +y face (steps_side = +1) or -y face.
        ly = steps_side * (d / 2 + tread * (n - k - 0.5))
        p.box(0, ly, 0, sw, tread, rise * (k + 1), deck)
    # Rail on the other three sides, 1 m above the deck.
    rail_h = 1.0
    for ly in (-steps_side * (d / 2 - 0.03),):
        if glass is not None:
            p.box(0, ly, h, w, 0.02, rail_h, glass, obstacle=False)
        p.box(0, ly, h + rail_h, w, 0.05, 0.05, rail, obstacle=False)
    for sx in (-1, 1):
        p.box(sx * (w / 2 - 0.03), 0, h + rail_h, 0.05, d, 0.05, rail, obstacle=False)
        for ly in np.linspace(-d / 2 + 0.05, d / 2 - 0.05, max(2, int(d / 1.0) + 1)):
            p.box(sx * (w / 2 - 0.03), float(ly), h, 0.04, 0.04, rail_h, rail, obstacle=False)


def pendant(b, x, y, z_ceiling, drop, shade: HeldoutMaterial, glow: HeldoutMaterial, radius=0.22) -> float:
    """A pendant lamp (cord, cone shade, glowing bulb); returns the height of the light point."""
    p = Local(b, x, y, 0.0)
    z = z_ceiling - drop
    p.cyl(0, 0, z + 0.25, 0.006, drop - 0.25, shade, obstacle=False, segments=4)
    frustum(b, (x, y, z), radius, 0.05, 0.25, shade, 16, obstacle=False, cap_bottom=False)
    p.cyl(0, 0, z + 0.02, 0.07, 0.06, glow, obstacle=False, segments=10)
    return z - 0.08


def high_bay(b, x, y, z, shade: HeldoutMaterial, glow: HeldoutMaterial) -> float:
    """An industrial high-bay lamp hanging at ``z`` (its mouth); returns the light point height."""
    frustum(b, (x, y, z), 0.32, 0.12, 0.3, shade, 16, obstacle=False, cap_bottom=False)
    Local(b, x, y, 0.0).cyl(0, 0, z + 0.02, 0.25, 0.02, glow, obstacle=False, segments=16)
    return z - 0.15


def panel_light(b, x, y, z_ceiling, yaw, glow: HeldoutMaterial, frame: HeldoutMaterial, size=0.6) -> float:
    """A recessed-looking square light panel just under the ceiling; returns the light point height."""
    p = Local(b, x, y, yaw)
    p.box(0, 0, z_ceiling - 0.03, size + 0.04, size + 0.04, 0.025, frame, obstacle=False)
    p.box(0, 0, z_ceiling - 0.035, size, size, 0.01, glow, obstacle=False)
    return z_ceiling - 0.35


def strip_light(b, x, y, z, yaw, length, glow: HeldoutMaterial, body: HeldoutMaterial) -> float:
    """A suspended linear light; returns the light point height."""
    p = Local(b, x, y, yaw)
    p.box(0, 0, z, length, 0.12, 0.06, body, obstacle=False)
    p.box(0, 0, z - 0.005, length - 0.04, 0.09, 0.01, glow, obstacle=False)
    return z - 0.25
