"""The families of the held-out style and :func:`make_heldout_scene`.

=============== ==============================================================================
``atrium``      a 16-26 m polygonal hall, 6-10 m high under a vault or gable, a mezzanine
                with a glass balustrade on columns, a skylight, a cafe of round tables,
                planted cones, a kiosk
``gallery``     a 9-16 m irregular polygon (or a skewed, cut rectangle) under a gable or
                shed ceiling, free-standing walls at odd angles hung with canvases,
                plinths with sculptures, glass vitrines, benches; often a dark floor
``corridor``    12-25 m long, 1.8-3 m wide, bending by 20-60 degrees once or twice; flat
                or stepped ceiling, lockers, benches, bins, a glass screen, doors at the ends
``workshop``    an L-shaped hall (arms 10-20 m, skewed, a chamfered inner corner) under a
                shed or stepped roof 4-7 m high, steel columns, tanks, drums, crate stacks,
                pallet racks, work benches, a platform with steps, aisle markings
``open_office`` a T- or U-shaped floor 12-22 m across, flat or stepped ceiling, desk rows
                with screens, round tables, felt partitions, a glass meeting box, cone plants
``loft``        an 8-13 m room with cut corners under a 3-6.3 m gable with exposed beams, a
                raised platform with steps, a kitchen island, lounge blocks, big windows
=============== ==============================================================================

``corridor``, ``atrium``, ``workshop`` and ``open_office`` are the large families: most
of their views reach walls beyond the sensor's 6 m range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pdcmap.data.heldout.builder import (
    HeldoutBuilder,
    HeldoutScene,
    Window,
    footprint_circle,
    footprint_rect,
    light_colour,
)
from pdcmap.data.heldout.furniture import (
    Local,
    bench,
    cone_plant,
    counter,
    crate_stack,
    desk_row,
    drums,
    high_bay,
    lounge_block,
    panel_light,
    partition,
    pendant,
    platform,
    plinth,
    rack,
    round_table,
    strip_light,
    tank,
    vitrine,
    workbench,
)
from pdcmap.data.heldout.geometry import (
    CeilingProfile,
    clip_to_polygon,
    counter_clockwise,
    flat_ceiling,
    horizontal_slab,
    line_spans_inside,
    points_in_polygon,
    profile_from_samples,
    prism,
    rotate,
)

HELDOUT_FAMILIES = ("atrium", "gallery", "corridor", "workshop", "open_office", "loft")
#: Families whose far walls mostly lie beyond the sensor's 6 m range.
HELDOUT_LARGE_FAMILIES = ("atrium", "corridor", "workshop", "open_office")
#: Seed-sequence key of the held-out style (keeps its streams apart from the training generator's).
HELDOUT_STYLE_KEY = 0x4E1D
_STREAM_SCENE = 0


@dataclass
class HeldoutSceneConfig:
    """Settings of the held-out scene generator.

    Attributes
    ----------
    furniture_density : float
        Multiplies furniture counts (0 gives empty rooms).
    window_probability : float
        Chance that a family that may have windows gets them.
    glass_probability : float
        Chance of each optional glass piece (screens, balustrades, meeting boxes, vitrines).
    dark_floor_probability : float
        Chance of a dark (IR-absorbing) floor, for families other than the gallery
        (which doubles it).
    segments : int
        Facets of round things.
    """

    furniture_density: float = 1.0
    window_probability: float = 0.6
    glass_probability: float = 0.7
    dark_floor_probability: float = 0.25
    segments: int = 20


# ---- outlines and ceilings ------------------------------------------------------------------


def _star_polygon(b: HeldoutBuilder, n: int, radius: float, jitter: float = 0.15, aspect=(0.7, 1.0)) -> np.ndarray:
    """An irregular polygon around the origin (star-shaped, so simple), corners at any angle."""
    a = np.sort(b.rng.uniform(0, 2 * math.pi, n))
    # Keep the corners spread out (no sliver edges).
    a = np.linspace(0, 2 * math.pi, n, endpoint=False) * 0.6 + a * 0.4 + b.u(0, 2 * math.pi)
    r = radius * (1 + b.rng.uniform(-jitter, jitter, n))
    pts = np.column_stack([r * np.cos(a), r * np.sin(a)])
    pts[:, 1] *= b.u(*aspect)
    return counter_clockwise(rotate(pts, b.u(0, math.pi)))


def _cut_rectangle(b: HeldoutBuilder, w: float, d: float, cuts: int) -> np.ndarray:
    """A rectangle with ``cuts`` corners cut off at random angles, skewed, turned at random."""
    corners = [np.array(p, dtype=np.float64) for p in ((0, 0), (w, 0), (w, d), (0, d))]
    which = set(int(i) for i in b.rng.choice(4, size=min(cuts, 4), replace=False))
    pts = []
    for i, c in enumerate(corners):
        if i in which:
            prev, nxt = corners[i - 1], corners[(i + 1) % 4]
            pts.append(c + (prev - c) / np.linalg.norm(prev - c) * b.u(1.0, min(3.5, 0.35 * min(w, d))))
            pts.append(c + (nxt - c) / np.linalg.norm(nxt - c) * b.u(1.0, min(3.5, 0.35 * min(w, d))))
        else:
            pts.append(c)
    return _skew_and_turn(b, np.array(pts), _shear(b, 0.0, 0.25))


def _shear(b: HeldoutBuilder, lo: float, hi: float) -> float:
    """A shear of magnitude ``lo``-``hi`` with a random sign."""
    return b.u(lo, hi) * (1 if b.chance(0.5) else -1)


def _skew_and_turn(b: HeldoutBuilder, pts: np.ndarray, shear: float) -> np.ndarray:
    """Shear (``x += shear * y``), centre and turn by a random angle; no corner stays at 90 degrees."""
    p = np.asarray(pts, dtype=np.float64).copy()
    p[:, 0] += shear * p[:, 1]
    p -= p.mean(axis=0)
    return counter_clockwise(rotate(p, b.u(0, 2 * math.pi)))


def _profile(b: HeldoutBuilder, outline: np.ndarray, kind: str, low: float, high: float,
             direction: np.ndarray | None = None) -> CeilingProfile:
    """A ceiling of ``kind`` between heights ``low`` and ``high`` over the outline."""
    if kind == "flat":
        return flat_ceiling(low)
    if direction is None:
        t = b.u(0, math.pi)
        direction = np.array([math.cos(t), math.sin(t)])
    d = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    u = outline @ d
    u0, u1 = float(u.min()) - 0.01, float(u.max()) + 0.01
    if kind == "shed":
        return profile_from_samples(d, [u0, u1], [low, high], "shed")
    if kind == "gable":
        mid = u0 + (u1 - u0) * b.u(0.35, 0.65)
        return profile_from_samples(d, [u0, mid, u1], [low, high, low], "gable")
    if kind == "vault":
        # A segmental barrel vault springing at ``low`` from the walls: 12 facets across.
        s = np.linspace(u0, u1, 13)
        half = 0.5 * (u1 - u0)
        x = (s - 0.5 * (u0 + u1)) / half
        return profile_from_samples(d, s, low + (high - low) * np.sqrt(np.clip(1 - x ** 2, 0, 1)) ** 0.8, "vault")
    if kind == "stepped":
        n = int(b.rng.integers(2, 4))
        cuts = np.sort(b.rng.uniform(0.25, 0.75, n - 1)) * (u1 - u0) + u0
        knots = np.concatenate([[u0], cuts, [u1]])
        heights = np.array([low if k % 2 else high for k in range(n)])
        if b.chance(0.5):
            heights = heights[::-1]
        return CeilingProfile(d, knots, heights.copy(), heights.copy(), "stepped")
    raise ValueError(f"unknown ceiling kind {kind!r}")


def _windows(b: HeldoutBuilder, edges, sill: tuple[float, float], head: tuple[float, float], width=(1.2, 3.5),
             max_per_edge: int = 3) -> list[Window]:
    """Windows on the given outline edges (spaced along each, clear of the corners)."""
    out = []
    for e in edges:
        a, d, length = b.edge(e)
        n = int(b.rng.integers(1, max_per_edge + 1))
        slots = np.linspace(0.6, length - 0.6, n + 1)
        for s_lo, s_hi in zip(slots[:-1], slots[1:]):
            w = min(b.u(*width), s_hi - s_lo - 0.4)
            if w < 0.8:
                continue
            s0 = b.u(s_lo + 0.2, s_hi - 0.2 - w)
            out.append(Window(e, s0, s0 + w, b.u(*sill), b.u(*head)))
    return out


def _long_edges(b: HeldoutBuilder, k: int, min_length: float = 3.0, exclude=()) -> list[int]:
    """Up to ``k`` random outline edges at least ``min_length`` long."""
    outline = b.outline
    n = len(outline)
    lengths = [(np.linalg.norm(outline[(e + 1) % n] - outline[e]), e) for e in range(n) if e not in exclude]
    good = [e for L, e in sorted(lengths, reverse=True) if L >= min_length]
    b.rng.shuffle(good)
    return good[:k]


def _wall_hangings(b: HeldoutBuilder, mats, count: int, z_range=(1.1, 1.9), size=((0.5, 1.6), (0.4, 1.2)),
                   depth=0.03) -> None:
    """Canvases / boards hung flat on the outline walls (no floor footprint)."""
    edges = b.wall_edges(1.6)
    for _ in range(count):
        e = edges[int(b.rng.integers(len(edges)))]
        a, d, length = b.edge(e)
        w = min(b.u(*size[0]), length - 0.8)
        h = b.u(*size[1])
        s = b.u(0.4 + w / 2, length - 0.4 - w / 2)
        inward = np.array([-d[1], d[0]])
        p = a + d * s + inward * (depth / 2 + 0.005)
        zc = b.u(*z_range)
        zc = min(zc, b.ceiling_at(p) - h / 2 - 0.2)
        if zc - h / 2 < 0.3:
            continue
        b.mesh.box((p[0], p[1], zc), (w, depth, h), mats[int(b.rng.integers(len(mats)))],
                   yaw=math.atan2(d[1], d[0]), obstacle=False)


def _plants(b: HeldoutBuilder, count: int, h_range=(0.8, 2.0), near_wall: bool = True) -> None:
    pot, leaves, trunk = b.pal.planter(), b.pal.greenery(), b.pal.plywood()
    for _ in range(count):
        h = b.u(*h_range)
        r = float(np.clip(0.12 * h + 0.1, 0.18, 0.6)) * 1.6
        spot = b.try_place(lambda x, y, yaw: footprint_circle(x, y, r), margin=0.25,
                           near_wall=r + 0.15 if near_wall else None)
        if spot:
            cone_plant(b.mesh, spot[0], spot[1], pot, leaves, h, b.rng, trunk=trunk)


def _round_tables(b: HeldoutBuilder, count: int, landmark: bool = True) -> None:
    top, base, seat = b.pal.powder_coat() if b.chance(0.5) else b.pal.plywood(), b.pal.black_steel(), b.pal.felt()
    for _ in range(count):
        r = b.u(0.35, 0.6)
        tall = b.chance(0.25)
        n_stools = int(b.rng.integers(0, 5))
        reach = r + (0.55 if n_stools else 0.05)
        spot = b.try_place(lambda x, y, yaw: footprint_circle(x, y, reach), margin=0.5)
        if spot:
            h = 1.05 if tall else 0.74
            round_table(b.mesh, spot[0], spot[1], r, top, base, h=h, stools=n_stools, seat=seat, rng=b.rng)
            if landmark:
                b.landmarks.append((spot[0], spot[1], h))


def _benches(b: HeldoutBuilder, count: int, near_wall: bool = False) -> None:
    seat, legs = b.pal.plywood() if b.chance(0.6) else b.pal.concrete(), b.pal.black_steel()
    for _ in range(count):
        length = b.u(1.2, 2.6)
        spot = b.try_place(lambda x, y, yaw: footprint_rect(x, y, yaw, length, 0.42), margin=0.4,
                           near_wall=0.35 if near_wall else None)
        if spot:
            bench(b.mesh, spot[0], spot[1], spot[2], length, seat, legs)


def _columns(b: HeldoutBuilder, spacing: float, yaw: float, radius: float, round_: bool, mat,
             margin: float = 1.0) -> None:
    """A grid of floor-to-ceiling columns turned with the building."""
    o = b.outline
    centre = o.mean(axis=0)
    span = float(np.max(o.max(axis=0) - o.min(axis=0)))
    offset = b.rng.uniform(0, spacing, 2)
    for i in np.arange(-span, span, spacing):
        for j in np.arange(-span, span, spacing):
            p = centre + rotate(np.array([[i + offset[0], j + offset[1]]]), yaw)[0]
            fp = footprint_circle(p[0], p[1], radius) if round_ else footprint_rect(p[0], p[1], yaw, 2 * radius,
                                                                                 2 * radius)
            if not b.fits(fp, margin=margin - radius):
                continue
            b.claim(fp)
            top = b.ceiling_at(p) + 0.05
            if round_:
                b.mesh.cylinder((p[0], p[1], 0.0), radius, top, mat, segments=b.segments)
            else:
                prism(b.mesh, fp, 0.0, top, mat)
            b.landmarks.append((p[0], p[1], 1.5))


def _light_grid(b: HeldoutBuilder, spacing: float, kind: str, intensity: tuple[float, float], drop=(0.5, 1.0)) -> None:
    """Fittings on a jittered lattice, each with its point light."""
    shade = b.pal.black_steel() if b.chance(0.6) else b.pal.powder_coat()
    glow = b.pal.emitter(_kelvin(b), 3.0)
    yaw = b.u(0, math.pi)
    for p in b.light_positions(spacing):
        zc = b.ceiling_at(p)
        if kind == "pendant":
            z = pendant(b.mesh, p[0], p[1], zc, min(b.u(*drop), zc - 2.2), shade, glow)
        elif kind == "high_bay":
            z = high_bay(b.mesh, p[0], p[1], zc - min(b.u(*drop), zc - 2.8), shade, glow)
        elif kind == "panel":
            z = panel_light(b.mesh, p[0], p[1], zc, yaw, glow, shade)
        elif kind == "strip":
            z = strip_light(b.mesh, p[0], p[1], zc - min(b.u(*drop), zc - 2.3), yaw, b.u(1.2, 2.4), glow, shade)
        else:
            raise ValueError(kind)
        b.add_light((p[0], p[1], z), b.u(*intensity))


def _kelvin(b: HeldoutBuilder) -> tuple[float, float, float]:
    """The colour of the scene's light fittings."""
    return light_colour(b.kelvin)


# ---- families --------------------------------------------------------------------------------


def _atrium(b: HeldoutBuilder, cfg: HeldoutSceneConfig) -> None:
    outline = _star_polygon(b, int(b.rng.integers(6, 10)), b.u(8.5, 13.0), aspect=(0.65, 1.0))
    low, high = b.u(6.0, 7.5), 0.0
    high = low + b.u(1.5, 3.0)
    kind = "vault" if b.chance(0.5) else "gable"
    profile = _profile(b, outline, kind, low, high)
    b.plan(outline, profile)
    # The mezzanine runs along the longest edge; windows go elsewhere.
    n = len(outline)
    lengths = [np.linalg.norm(outline[(e + 1) % n] - outline[e]) for e in range(n)]
    mez_edge = int(np.argmax(lengths))
    windows = []
    if b.chance(cfg.window_probability):
        windows = _windows(b, _long_edges(b, 2, 4.0, exclude={mez_edge, (mez_edge - 1) % n, (mez_edge + 1) % n}),
                           (0.3, 0.8), (3.0, 4.8), (1.5, 4.0), 2)
    b.room(b.pal.wall(), b.pal.floor(cfg.dark_floor_probability), b.pal.ceiling(), windows)
    # Mezzanine: a slab band along the longest edge, on columns, with a balustrade.
    a, d, length = b.edge(mez_edge)
    inward = np.array([-d[1], d[0]])
    width = b.u(3.0, 4.5)
    zm = b.u(3.2, 3.8)
    band = np.array([a - d * 40, a + d * 40, a + d * 40 + inward * width, a - d * 40 + inward * width])
    pieces = clip_to_polygon(band, b.outline)
    slab = b.pal.concrete()
    horizontal_slab(b.mesh, pieces, zm - 0.3, zm, slab)
    glass = b.pal.glass() if b.chance(cfg.glass_probability) else None
    rail, col_mat = b.pal.stainless(), b.pal.concrete() if b.chance(0.5) else b.pal.powder_coat()
    offset = float(inward @ a) + width
    for p0, p1 in line_spans_inside(b.outline, inward, offset):
        yaw = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
        L = float(np.linalg.norm(p1 - p0))
        mid = 0.5 * (p0 + p1)
        b.mesh.quad([(p0[0], p0[1], zm - 0.3), (p1[0], p1[1], zm - 0.3), (p1[0], p1[1], zm), (p0[0], p0[1], zm)], slab)
        bal = mid - inward * 0.05
        if glass is not None:
            b.mesh.box((bal[0], bal[1], zm + 0.55), (L, 0.02, 1.1), glass, yaw=yaw, obstacle=False)
        else:
            for s in np.arange(0.1, L, 0.15):
                q = p0 + (p1 - p0) * (s / L) - inward * 0.05
                b.mesh.box((q[0], q[1], zm + 0.55), (0.02, 0.02, 1.1), rail, yaw=yaw, obstacle=False)
        b.mesh.box((bal[0], bal[1], zm + 1.12), (L, 0.06, 0.05), rail, yaw=yaw, obstacle=False)
        n_cols = max(1, int(L / b.u(4.0, 6.0)))
        for k in range(n_cols):
            q = p0 + (p1 - p0) * ((k + 0.5) / n_cols) - inward * 0.45
            fp = footprint_circle(q[0], q[1], 0.25)
            if b.fits(fp, margin=0.05):
                b.claim(fp)
                b.mesh.cylinder((q[0], q[1], 0.0), 0.22, zm - 0.3, col_mat, segments=b.segments)
                b.landmarks.append((q[0], q[1], 1.5))
        # Lights under the slab.
        for k in range(max(1, int(L / 3.5))):
            q = p0 + (p1 - p0) * ((k + 0.5) / max(1, int(L / 3.5))) - inward * (width * 0.5)
            if points_in_polygon(b.outline, q[None])[0]:
                panel_light(b.mesh, q[0], q[1], zm - 0.3, yaw, b.pal.emitter(_kelvin(b), 2.5), slab, size=0.5)
                b.add_light((q[0], q[1], zm - 0.6), b.u(0.5, 1.0))
    # Skylight: a glazed strip under the apex, the sky just above it.
    apex_dir = profile.direction if kind != "flat" else np.array([1.0, 0.0])
    u_apex = float(profile.knots[int(np.argmax(np.concatenate([profile.low, profile.high[-1:]])))])
    tangent = np.array([-apex_dir[1], apex_dir[0]])
    half = b.u(0.8, 1.6)
    strip = np.array([apex_dir * (u_apex - half) - tangent * 40, apex_dir * (u_apex - half) + tangent * 40,
                      apex_dir * (u_apex + half) + tangent * 40, apex_dir * (u_apex + half) - tangent * 40])
    sky_pieces = [q for q in clip_to_polygon(strip, b.outline)]
    if sky_pieces:
        pts = np.concatenate(sky_pieces)
        z_sky = float(profile.height(pts).min()) - 0.15
        sky, sk_glass = b.pal.sky(), b.pal.glass()
        for q in sky_pieces:
            fan = np.array([[0, i, i + 1] for i in range(1, len(q) - 1)])
            b.mesh.add(np.column_stack([q, np.full(len(q), z_sky + 0.1)]), fan, sky)
            b.mesh.add(np.column_stack([q, np.full(len(q), z_sky)]), fan, sk_glass)
    # Furniture: a cafe, benches, trees, a kiosk.
    _round_tables(b, b.count(4, 9))
    _benches(b, b.count(2, 5))
    _plants(b, b.count(3, 6), (1.6, 4.0), near_wall=False)
    if b.count(1, 1):
        r = b.u(0.8, 1.4)
        spot = b.try_place(lambda x, y, yaw: footprint_circle(x, y, r * 1.6 + 0.1), margin=1.0)
        if spot:
            counter(b.mesh, spot[0], spot[1], spot[2], int(b.rng.integers(5, 9)), r, b.pal.glossy_panel(),
                    b.pal.stainless(), stretch=b.u(1.0, 1.6))
            b.landmarks.append((spot[0], spot[1], 1.05))
    _light_grid(b, b.u(5.0, 7.0), "pendant", (1.5, 3.5), drop=(1.5, 3.5))
    b.accent_lights(0.4)


def _gallery(b: HeldoutBuilder, cfg: HeldoutSceneConfig) -> None:
    if b.chance(0.5):
        outline = _star_polygon(b, int(b.rng.integers(5, 9)), b.u(4.5, 8.0), jitter=0.25)
    else:
        outline = _cut_rectangle(b, b.u(9.0, 16.0), b.u(6.0, 11.0), int(b.rng.integers(1, 3)))
    kind = b.rng.choice(["gable", "shed", "flat"])
    low = b.u(3.4, 4.2)
    profile = _profile(b, outline, str(kind), low, low + b.u(0.8, 2.0))
    b.plan(outline, profile)
    wall = b.pal.wall()
    b.room(wall, b.pal.floor(min(1.0, 2 * cfg.dark_floor_probability)), b.pal.ceiling(),
           wall_margin=0.4)
    canvases = [b.pal.canvas() for _ in range(int(b.rng.integers(3, 7)))]
    _wall_hangings(b, canvases, b.count(5, 12), size=((0.6, 2.2), (0.5, 1.6)))
    # Free-standing walls at odd angles, hung on both faces.
    for _ in range(b.count(2, 4)):
        length, th, h = b.u(2.0, 5.0), b.u(0.15, 0.25), b.u(2.2, min(3.0, low - 0.3))
        spot = b.try_place(lambda x, y, yaw: footprint_rect(x, y, yaw, length, th), margin=1.1)
        if spot:
            x, y, yaw = spot
            fp = footprint_rect(x, y, yaw, length, th)
            prism(b.mesh, fp, 0.0, h, wall)
            for side in (-1, 1):
                p = Local(b.mesh, x, y, yaw)
                w = min(length - 0.6, b.u(0.8, 2.0))
                p.box(0, side * (th / 2 + 0.015), b.u(0.9, 1.3), w, 0.03, b.u(0.6, 1.1),
                      canvases[int(b.rng.integers(len(canvases)))], obstacle=False)
    base, art = b.pal.wall(), b.pal.glossy_panel() if b.chance(0.5) else b.pal.stainless()
    for _ in range(b.count(3, 7)):
        spot = b.try_place(lambda x, y, yaw: footprint_rect(x, y, yaw, 0.9, 0.9), margin=0.7)
        if spot:
            plinth(b.mesh, spot[0], spot[1], spot[2], base, art, b.rng)
            b.landmarks.append((spot[0], spot[1], 1.2))
    for _ in range(b.count(1, 3) if b.chance(cfg.glass_probability) else 0):
        w, d = b.u(0.8, 1.8), b.u(0.5, 0.9)
        spot = b.try_place(lambda x, y, yaw: footprint_rect(x, y, yaw, w, d), margin=0.7)
        if spot:
            vitrine(b.mesh, spot[0], spot[1], spot[2], w, d, base, b.pal.glass(), b.pal.powder_coat())
            b.landmarks.append((spot[0], spot[1], 1.1))
    _benches(b, b.count(1, 3))
    # Track lights: spots 0.8-1.2 m off the walls, aimed (by position) at the hangings.
    body = b.pal.black_steel()
    for e in b.wall_edges(2.0):
        a, d, length = b.edge(e)
        inward = np.array([-d[1], d[0]])
        n = max(1, int(length / b.u(2.5, 3.5)))
        for k in range(n):
            p = a + d * ((k + 0.5) * length / n) + inward * b.u(0.8, 1.2)
            if not points_in_polygon(b.outline, p[None])[0]:
                continue
            zc = b.ceiling_at(p)
            b.mesh.cylinder((p[0], p[1], zc - 0.35), 0.05, 0.35, body, obstacle=False, segments=8)
            b.add_light((p[0], p[1], zc - 0.5), b.u(0.35, 0.9))
    b.accent_lights(0.2)


def _corridor_outline(b: HeldoutBuilder) -> tuple[np.ndarray, np.ndarray, float]:
    """Outline, centre line and width of a corridor bending at non-right angles."""
    legs = int(b.rng.integers(2, 4))
    total = b.u(12.0, 25.0)
    lengths = b.rng.dirichlet(np.ones(legs)) * (total - 4.0 * legs) + 4.0
    width = b.u(1.8, 3.0)
    heading = b.u(0, 2 * math.pi)
    pts = [np.zeros(2)]
    for k, L in enumerate(lengths):
        if k:
            heading += math.radians(b.u(20.0, 60.0)) * (1 if b.chance(0.5) else -1)
        pts.append(pts[-1] + L * np.array([math.cos(heading), math.sin(heading)]))
    centre = np.array(pts)
    left, right = [], []
    for i in range(len(centre)):
        if i == 0:
            t = centre[1] - centre[0]
        elif i == len(centre) - 1:
            t = centre[-1] - centre[-2]
        else:
            t1 = (centre[i] - centre[i - 1]) / np.linalg.norm(centre[i] - centre[i - 1])
            t2 = (centre[i + 1] - centre[i]) / np.linalg.norm(centre[i + 1] - centre[i])
            t = t1 + t2
        t = t / np.linalg.norm(t)
        nrm = np.array([-t[1], t[0]])
        scale = 1.0
        if 0 < i < len(centre) - 1:  # miter join
            t1 = (centre[i] - centre[i - 1]) / np.linalg.norm(centre[i] - centre[i - 1])
            scale = 1.0 / max(float(nrm @ np.array([-t1[1], t1[0]])), 0.3)
        left.append(centre[i] + nrm * width / 2 * scale)
        right.append(centre[i] - nrm * width / 2 * scale)
    outline = counter_clockwise(np.array(right + left[::-1]))
    shift = outline.mean(axis=0)
    return outline - shift, centre - shift, width


def _corridor(b: HeldoutBuilder, cfg: HeldoutSceneConfig) -> None:
    outline, centre, width = _corridor_outline(b)
    h = b.u(2.5, 3.0)
    if b.chance(0.4):
        d = centre[1] - centre[0]
        profile = _profile(b, outline, "stepped", h - b.u(0.3, 0.5), h, direction=d)
    else:
        profile = flat_ceiling(h)
    b.plan(outline, profile)
    windows = []
    if b.chance(cfg.window_probability * 0.7):
        windows = _windows(b, _long_edges(b, 1, 5.0), (0.9, 1.1), (2.0, min(2.3, h - 0.2)), (1.0, 2.2), 3)
    b.room(b.pal.wall(), b.pal.floor(cfg.dark_floor_probability), b.pal.ceiling(), windows,
           wall_margin=0.05)
    # Doors at both ends (flush panels on the end walls).
    door = b.pal.black_steel() if b.chance(0.5) else b.pal.plywood()
    k = len(outline)
    n_legs = len(centre) - 1
    for e in (n_legs, k - 1):  # the two short end edges of the outline
        a, d, length = b.edge(e)
        if length > 1.3:
            inward = np.array([-d[1], d[0]])
            p = a + d * (length / 2) + inward * 0.02
            b.mesh.box((p[0], p[1], 1.05), (min(1.0, length - 0.4), 0.04, 2.1), door, yaw=math.atan2(d[1], d[0]),
                       obstacle=False)
    # Lockers, benches, bins and plants along the walls; at most half the width is used.
    body = b.pal.powder_coat()
    for _ in range(b.count(1, 3)):
        n = int(b.rng.integers(3, 9))
        spot = b.try_place(lambda x, y, yaw: footprint_rect(x, y, yaw, 0.45 * n, 0.5), margin=0.2,
                           near_wall=0.27)
        if spot:
            x, y, yaw = spot
            p = Local(b.mesh, x, y, yaw)
            for i in range(n):
                p.box(-0.45 * n / 2 + (i + 0.5) * 0.45, 0, 0.1, 0.44, 0.5, b.u(1.7, 1.9), body)
    seat, legs = b.pal.plywood(), b.pal.black_steel()
    for _ in range(b.count(1, 3)):
        L = b.u(1.2, 2.0)
        spot = b.try_place(lambda x, y, yaw: footprint_rect(x, y, yaw, L, 0.4), margin=0.2, near_wall=0.22)
        if spot:
            bench(b.mesh, spot[0], spot[1], spot[2], L, seat, legs, depth=0.4)
    bin_mat = b.pal.stainless() if b.chance(0.5) else b.pal.powder_coat()
    for _ in range(b.count(1, 3)):
        spot = b.try_place(lambda x, y, yaw: footprint_circle(x, y, 0.22), margin=0.2, near_wall=0.25)
        if spot:
            b.mesh.cylinder((spot[0], spot[1], 0.0), 0.2, 0.75, bin_mat, segments=14)
    _plants(b, b.count(0, 2), (0.8, 1.6))
    # A glass screen across part of the corridor (people pass beside it).
    if width > 2.2 and b.chance(cfg.glass_probability * 0.6):
        i = int(b.rng.integers(n_legs))
        t = b.u(0.3, 0.7)
        c = centre[i] + (centre[i + 1] - centre[i]) * t
        d = (centre[i + 1] - centre[i]) / np.linalg.norm(centre[i + 1] - centre[i])
        nrm = np.array([-d[1], d[0]])
        L = width * b.u(0.3, 0.45)
        p = c + nrm * (width / 2 - L / 2 - 0.02)
        fp = footprint_rect(p[0], p[1], math.atan2(nrm[1], nrm[0]), L, 0.04)
        if b.fits(fp, 0.0):
            b.claim(fp)
            partition(b.mesh, p[0], p[1], math.atan2(nrm[1], nrm[0]), L, 2.0, b.pal.glass(), legs, 0.02, 0.05)
    # Strip lights along the centre line, every 3-5 m.
    glow, lbody = b.pal.emitter(_kelvin(b), 3.0), b.pal.powder_coat()
    spacing = b.u(3.0, 5.0)
    for i in range(n_legs):
        a, c = centre[i], centre[i + 1]
        L = float(np.linalg.norm(c - a))
        yaw = math.atan2(c[1] - a[1], c[0] - a[0])
        for s in np.arange(spacing / 2, L, spacing):
            p = a + (c - a) * (s / L)
            zc = b.ceiling_at(p)
            z = strip_light(b.mesh, p[0], p[1], zc - 0.08, yaw, 1.2, glow, lbody)
            b.add_light((p[0], p[1], z), b.u(0.45, 1.1))
        b.landmarks.append((*(0.5 * (a + c)), 1.0))
    b.accent_lights(0.25)


def _l_outline(b: HeldoutBuilder) -> np.ndarray:
    A, B = b.u(10.0, 20.0), b.u(10.0, 18.0)
    wa, wb = b.u(6.0, min(10.0, B - 3)), b.u(6.0, min(10.0, A - 3))
    c = b.u(1.0, 3.0)
    pts = np.array([(0, 0), (A, 0), (A, wa), (wb + c, wa), (wb, wa + c), (wb, B), (0, B)], dtype=np.float64)
    return _skew_and_turn(b, pts, _shear(b, 0.1, 0.27))


def _workshop(b: HeldoutBuilder, cfg: HeldoutSceneConfig) -> None:
    outline = _l_outline(b)
    low = b.u(4.0, 5.5)
    kind = "shed" if b.chance(0.6) else "stepped"
    profile = _profile(b, outline, kind, low, low + b.u(1.0, 2.0))
    b.plan(outline, profile)
    windows = []
    if b.chance(cfg.window_probability):
        # Clerestory windows high up in the long walls.
        windows = _windows(b, _long_edges(b, 3, 6.0), (low - 1.9, low - 1.5), (low - 0.5, low - 0.3),
                           (1.5, 3.0), 3)
    wall = b.pal.wall()
    b.room(wall, b.pal.floor(cfg.dark_floor_probability) if b.chance(0.5) else b.pal.concrete(),
           b.pal.ceiling() if b.chance(0.3) else b.pal.concrete(), windows, wall_margin=0.3)
    # The building's axis: the first outline edge's direction.
    a, d, _ = b.edge(0)
    yaw = math.atan2(d[1], d[0])
    steel = b.pal.powder_coat() if b.chance(0.5) else b.pal.black_steel()
    _columns(b, b.u(5.0, 7.0), yaw, 0.16, False, steel, margin=1.2)
    crates = [b.pal.cardboard(), b.pal.plywood(), b.pal.powder_coat()]
    for _ in range(b.count(1, 3)):
        r, h = b.u(0.5, 1.4), b.u(1.5, 3.5)
        spot = b.try_place(lambda x, y, yaw_: footprint_circle(x, y, r + 0.2), margin=0.8)
        if spot:
            top = tank(b.mesh, spot[0], spot[1], r, min(h, low - 1.2), b.pal.stainless() if b.chance(0.6)
                       else b.pal.powder_coat(), steel, on_legs=b.chance(0.5), segments=b.segments + 4)
            b.landmarks.append((spot[0], spot[1], 0.5 * top))
    drum_mats = [b.pal.powder_coat(), b.pal.powder_coat(), b.pal.black_steel()]
    for _ in range(b.count(1, 3)):
        spot = b.try_place(lambda x, y, yaw_: footprint_circle(x, y, 1.0), margin=0.5)
        if spot:
            drums(b.mesh, spot[0], spot[1], drum_mats, b.rng)
    for _ in range(b.count(3, 8)):
        spot = b.try_place(lambda x, y, yaw_: footprint_circle(x, y, 0.85), margin=0.5)
        if spot:
            top = crate_stack(b.mesh, spot[0], spot[1], spot[2], crates, b.rng)
            b.landmarks.append((spot[0], spot[1], 0.5 * top))
    deck, goods = b.pal.plywood(), crates + [b.pal.felt()]
    for _ in range(b.count(1, 3)):
        L, D = b.u(4.0, 8.0), b.u(0.9, 1.2)
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, L, D), margin=0.4, near_wall=D / 2 + 0.1)
        if spot:
            rack(b.mesh, spot[0], spot[1], spot[2], L, D, min(b.u(2.4, 4.0), low - 0.6), steel, deck, goods, b.rng)
    board = b.pal.plywood()
    for _ in range(b.count(1, 3)):
        L = b.u(1.8, 3.2)
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, L, 0.8), margin=0.4, near_wall=0.45)
        if spot:
            workbench(b.mesh, spot[0], spot[1], spot[2], L, b.pal.plywood(), steel, board)
    if b.chance(0.6 * min(1.0, cfg.furniture_density)):
        w, dd, h = b.u(3.0, 5.0), b.u(2.5, 4.0), b.u(0.35, 0.7)
        n_steps = max(1, int(math.ceil(h / 0.17)))
        reach = dd + 2 * 0.3 * n_steps
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, w, reach), margin=0.8)
        if spot:
            x, y, yw = spot
            # Shift so the platform plus its steps fill the claimed footprint.
            c = Local(b.mesh, x, y, yw).at(0, -0.3 * n_steps)
            platform(b.mesh, c[0], c[1], yw, w, dd, h, b.pal.plywood(), steel,
                     b.pal.glass() if b.chance(cfg.glass_probability * 0.5) else None)
            b.landmarks.append((c[0], c[1], h + 0.5))
    # Aisle markings: painted lines along the building axis.
    paint = b.pal.marking()
    centre = b.outline.mean(axis=0)
    nrm = np.array([-d[1], d[0]])
    for off in np.arange(-12.0, 12.0, b.u(3.5, 6.0)):
        for p0, p1 in line_spans_inside(b.outline, nrm, float(nrm @ centre) + off):
            L = float(np.linalg.norm(p1 - p0)) - 0.8
            if L > 1.0:
                m = 0.5 * (p0 + p1)
                b.mesh.box((m[0], m[1], 0.002), (L, 0.08, 0.004), paint, yaw=yaw, obstacle=False)
    _light_grid(b, b.u(4.0, 5.5), "high_bay", (1.5, 3.2), drop=(0.8, 1.5))
    b.accent_lights(0.15)


def _office_outline(b: HeldoutBuilder) -> np.ndarray:
    W, D = b.u(14.0, 22.0), b.u(11.0, 18.0)
    arm = b.u(5.0, 8.0)
    if b.chance(0.5):  # T: a bar along the top and a stem down the middle
        s0 = b.u(arm, W - 2 * arm) if W > 3 * arm else (W - arm) / 2
        pts = [(s0, 0), (s0 + arm, 0), (s0 + arm, D - arm), (W, D - arm), (W, D), (0, D), (0, D - arm), (s0, D - arm)]
    else:  # U: two arms joined at the bottom
        pts = [(0, 0), (W, 0), (W, D), (W - arm, D), (W - arm, arm), (arm, arm), (arm, D), (0, D)]
    pts = np.array(pts, dtype=np.float64)
    return _skew_and_turn(b, pts, _shear(b, 0.18, 0.3))


def _open_office(b: HeldoutBuilder, cfg: HeldoutSceneConfig) -> None:
    outline = _office_outline(b)
    h = b.u(2.7, 3.2)
    profile = _profile(b, outline, "stepped", h - b.u(0.3, 0.45), h) if b.chance(0.4) else flat_ceiling(h)
    b.plan(outline, profile)
    windows = []
    if b.chance(cfg.window_probability):
        windows = _windows(b, _long_edges(b, 3, 5.0), (0.7, 0.9), (2.2, min(2.5, profile.min_height() - 0.15)),
                           (1.5, 3.5), 3)
    b.room(b.pal.wall(), b.pal.floor(cfg.dark_floor_probability), b.pal.ceiling(), windows,
           wall_margin=0.3)
    top, frame, screen = b.pal.plywood() if b.chance(0.5) else b.pal.powder_coat(), b.pal.black_steel(), b.pal.felt()
    a, d, _ = b.edge(0)
    yaw0 = math.atan2(d[1], d[0])
    for _ in range(b.count(2, 6)):
        n = int(b.rng.integers(2, 5))
        w, dd = b.u(1.4, 1.8), b.u(0.7, 0.8)
        yaw = yaw0 + (0 if b.chance(0.7) else b.u(-0.6, 0.6))
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw, n * w + 1.2, 2 * dd + 1.4), margin=0.2)
        if spot:
            desk_row(b.mesh, spot[0], spot[1], yaw, n, top, frame, screen, w, dd)
            b.landmarks.append((spot[0], spot[1], 0.9))
    _round_tables(b, b.count(2, 4))
    for _ in range(b.count(2, 5)):
        L, H = b.u(1.2, 2.4), b.u(1.2, 1.7)
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, L, 0.5), margin=0.5)
        if spot:
            partition(b.mesh, spot[0], spot[1], spot[2], L, H, b.pal.felt(), frame)
    if b.chance(cfg.glass_probability):
        w, dd = b.u(3.0, 5.0), b.u(2.5, 4.0)
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, w, dd), margin=1.0)
        if spot:
            x, y, yaw = spot
            glass, mh = b.pal.glass(), min(2.5, profile.min_height() - 0.2)
            p = Local(b.mesh, x, y, yaw)
            door = b.u(-w / 2 + 0.6, w / 2 - 1.5)
            for ly, sx in ((-dd / 2, w), (dd / 2, w)):
                if ly < 0:  # the front wall has a doorway
                    p.box((-w / 2 + door) / 2, ly, 0, door + w / 2, 0.03, mh, glass)
                    p.box((door + 0.9 + w / 2) / 2, ly, 0, w / 2 - door - 0.9, 0.03, mh, glass)
                else:
                    p.box(0, ly, 0, sx, 0.03, mh, glass)
            for lx in (-w / 2, w / 2):
                p.box(lx, 0, 0, 0.03, dd, mh, glass)
            p.box(0, 0, mh, w + 0.06, dd + 0.06, 0.08, frame, obstacle=False)
            for lx in (-w / 2, w / 2):
                for ly in (-dd / 2, dd / 2):
                    p.box(lx, ly, 0, 0.06, 0.06, mh, frame)
            c = p.at(0, 0.2)
            round_table(b.mesh, c[0], c[1], b.u(0.5, 0.7), top, frame)
            b.landmarks.append((x, y, 1.2))
    _plants(b, b.count(3, 6), (0.8, 2.0))
    for _ in range(b.count(1, 3)):
        w = b.u(1.6, 2.6)
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, w, 0.9), margin=0.4, near_wall=0.5)
        if spot:
            lounge_block(b.mesh, spot[0], spot[1], spot[2], w, b.pal.felt(), frame)
    _light_grid(b, b.u(2.4, 3.2), "panel", (0.45, 0.9))
    b.accent_lights(0.2)


def _loft(b: HeldoutBuilder, cfg: HeldoutSceneConfig) -> None:
    W, D = b.u(8.0, 13.0), b.u(6.0, 10.0)
    outline = _cut_rectangle(b, W, D, int(b.rng.integers(1, 3)))
    low = b.u(3.0, 3.8)
    d = (outline[1] - outline[0]) / np.linalg.norm(outline[1] - outline[0])
    across = np.array([-d[1], d[0]])
    profile = _profile(b, outline, "gable", low, low + b.u(1.0, 2.5), direction=across)
    b.plan(outline, profile)
    windows = []
    if b.chance(cfg.window_probability + 0.2):
        windows = _windows(b, _long_edges(b, 2, 4.0), (0.4, 0.7), (2.5, min(3.0, low - 0.2)), (1.5, 3.0), 3)
    b.room(b.pal.wall(), b.pal.floor(cfg.dark_floor_probability), b.pal.ceiling(), windows,
           wall_margin=0.3)
    # Exposed tie beams across the room and a ridge beam.
    timber = b.pal.plywood() if b.chance(0.6) else b.pal.black_steel()
    u_ridge = float(profile.knots[1])
    yaw = math.atan2(d[1], d[0])
    for off in np.arange(-20.0, 20.0, b.u(2.5, 4.0)):
        for p0, p1 in line_spans_inside(b.outline, d, float(d @ b.outline.mean(axis=0)) + off):
            L = float(np.linalg.norm(p1 - p0))
            m = 0.5 * (p0 + p1)
            b.mesh.box((m[0], m[1], low - 0.15), (0.2, L, 0.25), timber, yaw=yaw, obstacle=False)
    for p0, p1 in line_spans_inside(b.outline, across, u_ridge):
        L = float(np.linalg.norm(p1 - p0))
        m = 0.5 * (p0 + p1)
        b.mesh.box((m[0], m[1], profile.max_height() - 0.15), (L, 0.2, 0.25), timber, yaw=yaw, obstacle=False)
    frame = b.pal.black_steel()
    if b.chance(0.6 * min(1.0, cfg.furniture_density)):
        w, dd, h = b.u(3.0, 5.0), b.u(2.0, 3.5), b.u(0.3, 0.5)
        n_steps = max(1, int(math.ceil(h / 0.17)))
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, w, dd + 0.6 * n_steps), margin=0.4,
                           near_wall=(dd + 0.6 * n_steps) / 2 + 0.05)
        if spot:
            x, y, yw = spot
            c = Local(b.mesh, x, y, yw).at(0, -0.3 * n_steps)
            platform(b.mesh, c[0], c[1], yw, w, dd, h, b.pal.floor(0.0), frame,
                     b.pal.glass() if b.chance(cfg.glass_probability * 0.5) else None)
            b.landmarks.append((c[0], c[1], h + 0.4))
    if b.count(1, 1):
        L = b.u(1.8, 3.0)
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, L + 0.2, 1.1), margin=0.9)
        if spot:
            counter(b.mesh, spot[0], spot[1], spot[2], 4, 0.55 * math.sqrt(2), b.pal.glossy_panel(), b.pal.stainless(),
                    stretch=L / 1.1, h=0.92)
            b.landmarks.append((spot[0], spot[1], 0.92))
    cover = b.pal.felt()
    for _ in range(b.count(2, 4)):
        w = b.u(1.6, 2.6)
        spot = b.try_place(lambda x, y, yaw_: footprint_rect(x, y, yaw_, w, 0.9), margin=0.4,
                           near_wall=0.5 if b.chance(0.5) else None)
        if spot:
            lounge_block(b.mesh, spot[0], spot[1], spot[2], w, cover, frame)
    _round_tables(b, b.count(1, 2))
    _plants(b, b.count(2, 5), (0.8, 2.2))
    _benches(b, b.count(0, 2), near_wall=True)
    _wall_hangings(b, [b.pal.canvas(), b.pal.canvas(), b.pal.glossy_panel()], b.count(1, 4))
    _light_grid(b, b.u(2.8, 4.0), "pendant", (0.4, 1.1), drop=(0.8, 2.0))
    b.accent_lights(0.3)


_BUILDERS = {"atrium": _atrium, "gallery": _gallery, "corridor": _corridor, "workshop": _workshop,
             "open_office": _open_office, "loft": _loft}


def heldout_seed_sequence(family: str, seed: int, stream: int, *extra: int) -> np.random.SeedSequence:
    """The held-out style's seed sequence of ``(family, seed)`` for one stream."""
    return np.random.SeedSequence([int(seed), HELDOUT_STYLE_KEY, HELDOUT_FAMILIES.index(family), stream, *extra])


def make_heldout_scene(family: str, seed: int, config: HeldoutSceneConfig | None = None) -> HeldoutScene:
    """Generate a seeded scene of the held-out style.

    Parameters
    ----------
    family : str
        One of :data:`HELDOUT_FAMILIES`.
    seed : int
        Any integer; the same ``(family, seed, config)`` gives the same scene.
    config : HeldoutSceneConfig, optional

    Returns
    -------
    HeldoutScene

    Raises
    ------
    ValueError
        For an unknown family.
    """
    if family not in HELDOUT_FAMILIES:
        raise ValueError(f"unknown held-out scene family {family!r}; choose one of {', '.join(HELDOUT_FAMILIES)}")
    cfg = config or HeldoutSceneConfig()
    rng = np.random.default_rng(heldout_seed_sequence(family, seed, _STREAM_SCENE))
    b = HeldoutBuilder(family, seed, rng, cfg.furniture_density, cfg.segments)
    _BUILDERS[family](b, cfg)
    return b.finish()
