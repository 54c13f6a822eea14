"""Plane geometry and mesh primitives of the held-out style: polygons, ceilings, prisms, cones.

Rooms of the held-out style are general simple polygons (walls at any angle, corners of
any angle, concave L / T / U shapes) with a ceiling height that varies across the room
(:class:`CeilingProfile`: flat, shed, gable, barrel vault or stepped). This module
holds the polygon operations the builder needs (triangulation by ear clipping, point in
polygon, convex clipping, where a line crosses a polygon) and the primitives the
training generator has no use for (prisms over convex footprints, cones and frustums,
domes), all added to a :class:`~pdcmap.data.scenes.mesh.MeshBuilder`.

Coordinates are metres in the z-up world frame; polygons are ``(K, 2)`` arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pdcmap.data.scenes import Material, MeshBuilder, Obstacle


def signed_area(poly: np.ndarray) -> float:
    """Signed area of a polygon (positive when counter-clockwise), m^2."""
    p = np.asarray(poly, dtype=np.float64)
    return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def counter_clockwise(poly: np.ndarray) -> np.ndarray:
    """The polygon with counter-clockwise vertex order, (K, 2) float64."""
    p = np.asarray(poly, dtype=np.float64)
    return p if signed_area(p) >= 0 else p[::-1].copy()


def rotate(points: np.ndarray, angle: float, centre=(0.0, 0.0)) -> np.ndarray:
    """Points (N, 2) rotated by ``angle`` radians about ``centre``."""
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])
    ctr = np.asarray(centre, dtype=np.float64)
    return (np.asarray(points, dtype=np.float64) - ctr) @ R.T + ctr


def points_in_polygon(poly: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Even-odd test of points (N, 2) against a simple polygon (K, 2); (N,) bool."""
    p = np.asarray(poly, dtype=np.float64)
    q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    x, y = q[:, 0:1], q[:, 1:2]
    ax, ay = p[:, 0][None, :], p[:, 1][None, :]
    bx, by = np.roll(p[:, 0], -1)[None, :], np.roll(p[:, 1], -1)[None, :]
    crosses = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = ax + (y - ay) * (bx - ax) / (by - ay)
    return np.count_nonzero(crosses & (x < xi), axis=1) % 2 == 1


def distance_to_edges(poly: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance (N,) in metres from points (N, 2) to the nearest edge of a closed polygon."""
    p = np.asarray(poly, dtype=np.float64)
    q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a = p[None, :, :]
    e = (np.roll(p, -1, axis=0) - p)[None, :, :]
    t = np.clip(np.einsum("nkc,nkc->nk", q[:, None, :] - a, e) / np.maximum(np.einsum("nkc,nkc->nk", e, e), 1e-12),
                0.0, 1.0)
    closest = a + t[..., None] * e
    return np.linalg.norm(q[:, None, :] - closest, axis=2).min(axis=1)


def triangulate_polygon(poly: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple polygon; (K - 2, 3) vertex indices.

    The triangles are counter-clockwise when the polygon is. Raises ValueError for a
    polygon that is not simple (no ear found).
    """
    p = np.asarray(poly, dtype=np.float64)
    orient = 1.0 if signed_area(p) >= 0 else -1.0
    idx = list(range(len(p)))
    tris = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3:
        guard += 1
        if guard > 10 * len(p) ** 2:
            raise ValueError("polygon is not simple: no ear found")
        n = len(idx)
        for k in range(n):
            i0, i1, i2 = idx[(k - 1) % n], idx[k], idx[(k + 1) % n]
            a, b, c = p[i0], p[i1], p[i2]
            if orient * cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate corner
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                q = p[j]
                if (orient * cross(a, b, q) >= -1e-12 and orient * cross(b, c, q) >= -1e-12
                        and orient * cross(c, a, q) >= -1e-12):
                    inside = True
                    break
            if not inside:
                tris.append((i0, i1, i2))
                del idx[k]
                break
        else:
            raise ValueError("polygon is not simple: no ear found")
    tris.append(tuple(idx))
    return np.array(tris, dtype=np.int64)


def clip_half_plane(poly: np.ndarray, normal: np.ndarray, offset: float, keep_below: bool = True) -> np.ndarray:
    """Clip a convex polygon to ``normal . p <= offset`` (or ``>=``); (M, 2), possibly empty."""
    p = np.asarray(poly, dtype=np.float64)
    if len(p) == 0:
        return p
    s = p @ np.asarray(normal, dtype=np.float64) - offset
    if not keep_below:
        s = -s
    out = []
    for k in range(len(p)):
        a, b = p[k], p[(k + 1) % len(p)]
        sa, sb = s[k], s[(k + 1) % len(p)]
        if sa <= 0:
            out.append(a)
        if (sa < 0 < sb) or (sb < 0 < sa):
            out.append(a + (b - a) * (sa / (sa - sb)))
    return np.array(out).reshape(-1, 2)


def line_spans_inside(poly: np.ndarray, normal: np.ndarray, offset: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The pieces of the line ``normal . p = offset`` inside a simple polygon, as end-point pairs."""
    p = np.asarray(poly, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    tangent = np.array([-n[1], n[0]])
    s = p @ n - offset
    s = np.where(np.abs(s) < 1e-9, 1e-9, s)  # a vertex on the line counts as just above it
    ts = []
    for k in range(len(p)):
        sa, sb = s[k], s[(k + 1) % len(p)]
        if (sa < 0) != (sb < 0):
            x = p[k] + (p[(k + 1) % len(p)] - p[k]) * (sa / (sa - sb))
            ts.append(float(x @ tangent))
    ts.sort()
    base = n * offset
    return [(base + tangent * ts[i], base + tangent * ts[i + 1]) for i in range(0, len(ts) - 1, 2)
            if ts[i + 1] - ts[i] > 1e-6]


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (monotone chain) of points (N, 2)."""
    pts = sorted(map(tuple, np.asarray(points, dtype=np.float64)))
    if len(pts) <= 2:
        return np.array(pts)

    def half(seq):
        out = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


@dataclass
class CeilingProfile:
    """Ceiling height as a piecewise-linear function of one horizontal coordinate.

    ``u = direction . (x, y)``; band ``k`` spans ``[knots[k], knots[k + 1]]`` with the
    height going linearly from ``low[k]`` to ``high[k]`` (metres above the floor). Where
    ``high[k] != low[k + 1]`` the ceiling steps (a vertical riser). Outside the knots the
    first and last band's end heights continue flat.

    Attributes
    ----------
    direction : ndarray, (2,)
        Unit vector across which the height varies.
    knots : ndarray, (B + 1,)
        Increasing ``u`` values in metres.
    low, high : ndarray, (B,)
        Height at the start and end of each band.
    kind : str
        ``flat``, ``shed``, ``gable``, ``vault`` or ``stepped`` (for the record).
    """

    direction: np.ndarray
    knots: np.ndarray
    low: np.ndarray
    high: np.ndarray
    kind: str = "flat"

    @property
    def bands(self) -> int:
        return len(self.low)

    def band_edges(self) -> list[tuple[float, float]]:
        """``(u0, u1)`` of each band, the outer ones extended to +-infinity."""
        k = self.knots
        edges = [(float(k[i]), float(k[i + 1])) for i in range(self.bands)]
        edges[0] = (-np.inf, edges[0][1])
        edges[-1] = (edges[-1][0], np.inf)
        return edges

    def band_height(self, band: int, u: np.ndarray) -> np.ndarray:
        """Height of band ``band`` at coordinates ``u`` (extrapolated flat beyond the knots)."""
        u0, u1 = float(self.knots[band]), float(self.knots[band + 1])
        t = np.clip((np.asarray(u, dtype=np.float64) - u0) / max(u1 - u0, 1e-12), 0.0, 1.0)
        return self.low[band] + t * (self.high[band] - self.low[band])

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ceiling height (N,) at points (N, 2); the higher side at a step."""
        u = np.asarray(xy, dtype=np.float64).reshape(-1, 2) @ self.direction
        band = np.clip(np.searchsorted(self.knots, u, side="right") - 1, 0, self.bands - 1)
        out = np.empty(len(u))
        for b in range(self.bands):
            m = band == b
            out[m] = self.band_height(b, u[m])
        return out

    def max_height(self) -> float:
        return float(max(self.low.max(), self.high.max()))

    def min_height(self) -> float:
        return float(min(self.low.min(), self.high.min()))


def flat_ceiling(h: float) -> CeilingProfile:
    return CeilingProfile(np.array([1.0, 0.0]), np.array([-1e3, 1e3]), np.array([h]), np.array([h]), "flat")


def profile_from_samples(direction, u: np.ndarray, h: np.ndarray, kind: str) -> CeilingProfile:
    """A continuous profile through samples ``(u_i, h_i)``."""
    u = np.asarray(u, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    return CeilingProfile(d / np.linalg.norm(d), u, h[:-1].copy(), h[1:].copy(), kind)


# ---- surfaces of a polygonal room ------------------------------------------------------------


def floor_surface(b: MeshBuilder, poly: np.ndarray, mat: Material, z: float = 0.0) -> None:
    """A horizontal polygon at height ``z`` (triangulated; not an obstacle)."""
    p = np.asarray(poly, dtype=np.float64)
    tris = triangulate_polygon(p)
    b.add(np.column_stack([p, np.full(len(p), z)]), tris, mat)


def _band_pieces(poly: np.ndarray, profile: CeilingProfile) -> list[tuple[int, np.ndarray]]:
    """Convex pieces of a polygon, each inside one ceiling band: ``(band, piece (M, 2))``."""
    p = np.asarray(poly, dtype=np.float64)
    tris = triangulate_polygon(p)
    d = profile.direction
    out = []
    for tri in tris:
        piece = p[tri]
        for band, (u0, u1) in enumerate(profile.band_edges()):
            q = piece
            if np.isfinite(u0):
                q = clip_half_plane(q, d, u0, keep_below=False)
            if np.isfinite(u1) and len(q):
                q = clip_half_plane(q, d, u1, keep_below=True)
            if len(q) >= 3 and abs(signed_area(q)) > 1e-8:
                out.append((band, q))
    return out


def ceiling_surface(b: MeshBuilder, poly: np.ndarray, profile: CeilingProfile, mat: Material) -> None:
    """The ceiling over a polygon following ``profile``, with risers where it steps."""
    for band, q in _band_pieces(poly, profile):
        z = profile.band_height(band, q @ profile.direction)
        k = len(q)
        fan = np.array([[0, i, i + 1] for i in range(1, k - 1)])
        b.add(np.column_stack([q, z]), fan, mat)
    for k in range(1, profile.bands):
        h_lo, h_hi = float(profile.high[k - 1]), float(profile.low[k])
        if abs(h_hi - h_lo) < 1e-6:
            continue
        for a, c in line_spans_inside(poly, profile.direction, float(profile.knots[k])):
            z0, z1 = min(h_lo, h_hi), max(h_lo, h_hi)
            b.quad([(a[0], a[1], z0), (c[0], c[1], z0), (c[0], c[1], z1), (a[0], a[1], z1)], mat)


def wall_pieces(a: np.ndarray, c: np.ndarray, profile: CeilingProfile) -> list[tuple[float, float, float, float]]:
    """A wall from ``a`` to ``c`` (2,) cut where the ceiling bands change:
    ``(s0, s1, top0, top1)`` in metres along the wall and heights of its top edge."""
    a = np.asarray(a, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    length = float(np.linalg.norm(c - a))
    ua, uc = float(a @ profile.direction), float(c @ profile.direction)
    out = []
    for band, (u0, u1) in enumerate(profile.band_edges()):
        # Parameter interval of the wall inside this band.
        if abs(uc - ua) < 1e-12:
            if not (u0 <= ua < u1 or (band == profile.bands - 1 and ua >= u0)):
                continue
            t0, t1 = 0.0, 1.0
        else:
            ta, tb = (u0 - ua) / (uc - ua), (u1 - ua) / (uc - ua)
            t0, t1 = max(0.0, min(ta, tb)), min(1.0, max(ta, tb))
            if t1 - t0 <= 1e-9:
                continue
        h0 = float(profile.band_height(band, ua + t0 * (uc - ua)))
        h1 = float(profile.band_height(band, ua + t1 * (uc - ua)))
        out.append((t0 * length, t1 * length, h0, h1))
    return sorted(out)


def wall_strip(b: MeshBuilder, a: np.ndarray, c: np.ndarray, s0: float, s1: float, z0: tuple[float, float],
               z1: tuple[float, float], mat: Material) -> None:
    """A vertical quad on the wall line ``a -> c`` between ``s0`` and ``s1`` metres along it,
    from bottom heights ``z0`` to top heights ``z1`` (at ``s0`` and ``s1``)."""
    a = np.asarray(a, dtype=np.float64)
    c = np.asarray(c, dtype=np.float64)
    e = (c - a) / max(float(np.linalg.norm(c - a)), 1e-12)
    p0, p1 = a + e * s0, a + e * s1
    if s1 - s0 <= 1e-6 or (z1[0] - z0[0] <= 1e-6 and z1[1] - z0[1] <= 1e-6):
        return
    b.quad([(p0[0], p0[1], z0[0]), (p1[0], p1[1], z0[1]), (p1[0], p1[1], z1[1]), (p0[0], p0[1], z1[0])], mat)


# ---- solids ----------------------------------------------------------------------------------


def prism(b: MeshBuilder, footprint: np.ndarray, z0: float, z1: float, mat: Material, obstacle: bool = True,
          top: bool = True) -> None:
    """A vertical prism over a convex footprint (K, 2) from ``z0`` to ``z1``."""
    f = counter_clockwise(footprint)
    k = len(f)
    if k < 3 or z1 - z0 <= 1e-6:
        return
    v = np.concatenate([np.column_stack([f, np.full(k, z0)]), np.column_stack([f, np.full(k, z1)])])
    i = np.arange(k)
    j = (i + 1) % k
    faces = [np.stack([i, j, j + k], 1), np.stack([i, j + k, i + k], 1),
             np.array([[0, m + 1, m] for m in range(1, k - 1)])]
    if top:
        faces.append(np.array([[k, k + m, k + m + 1] for m in range(1, k - 1)]))
    b.add(v, np.concatenate(faces), mat)
    if obstacle:
        b.obstacles.append(Obstacle(f.copy(), z0, z1))


def oriented_box(b: MeshBuilder, centre_xy, z0: float, size: tuple[float, float, float], yaw: float,
                 mat: Material, obstacle: bool = True) -> None:
    """A box standing at ``z0`` (its bottom), footprint ``size[:2]`` turned by ``yaw``."""
    b.box((centre_xy[0], centre_xy[1], z0 + size[2] / 2), size, mat, yaw=yaw, obstacle=obstacle)


def regular_polygon(centre, radius: float, sides: int, phase: float = 0.0) -> np.ndarray:
    """Vertices (sides, 2) of a regular polygon, counter-clockwise."""
    a = phase + np.arange(sides) * (2 * math.pi / sides)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def frustum(b: MeshBuilder, base, r0: float, r1: float, height: float, mat: Material, segments: int = 16,
            obstacle: bool = True, cap_bottom: bool = True) -> None:
    """A vertical cone frustum on ``base`` (3,): radius ``r0`` at the bottom, ``r1`` at the
    top (0 gives a cone)."""
    n = int(segments)
    a = np.arange(n) * (2 * math.pi / n)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    bx, by, bz = (float(x) for x in base)
    lo = np.column_stack([ring * r0 + (bx, by), np.full(n, bz)])
    hi = np.column_stack([ring * max(r1, 1e-4) + (bx, by), np.full(n, bz + height)])
    v = np.concatenate([lo, hi, [[bx, by, bz], [bx, by, bz + height]]])
    i = np.arange(n)
    j = (i + 1) % n
    faces = [np.stack([i, j, j + n], 1), np.stack([i, j + n, i + n], 1),
             np.stack([np.full(n, 2 * n + 1), i + n, j + n], 1)]
    if cap_bottom:
        faces.append(np.stack([np.full(n, 2 * n), j, i], 1))
    b.add(v, np.concatenate(faces), mat)
    if obstacle:
        b.obstacles.append(Obstacle(ring * max(r0, r1) + (bx, by), bz, bz + height))


def dome(b: MeshBuilder, base, radius: float, height: float, mat: Material, segments: int = 16, rings: int = 4) -> None:
    """A half-ellipsoid cap on ``base`` (3,) (tank heads, lamp shades); not an obstacle."""
    bz = float(base[2])
    for k in range(rings):
        a0, a1 = k * (math.pi / 2) / rings, (k + 1) * (math.pi / 2) / rings
        r0, r1 = radius * math.cos(a0), radius * math.cos(a1)
        z0, z1 = bz + height * math.sin(a0), bz + height * math.sin(a1)
        frustum(b, (base[0], base[1], z0), r0, r1, z1 - z0, mat, segments, obstacle=False, cap_bottom=False)


def clip_to_polygon(convex: np.ndarray, poly: np.ndarray) -> list[np.ndarray]:
    """Pieces (convex polygons) of a convex polygon inside a simple polygon, one per
    triangle of the simple polygon's ear-clipping triangulation."""
    p = np.asarray(poly, dtype=np.float64)
    out = []
    for tri in triangulate_polygon(p):
        piece = counter_clockwise(np.asarray(convex, dtype=np.float64))
        t = counter_clockwise(p[tri])
        for k in range(3):
            a, c = t[k], t[(k + 1) % 3]
            e = c - a
            normal = np.array([e[1], -e[0]])  # outward for a counter-clockwise triangle
            piece = clip_half_plane(piece, normal, float(normal @ a), keep_below=True)
            if len(piece) < 3:
                break
        if len(piece) >= 3 and abs(signed_area(piece)) > 1e-8:
            out.append(piece)
    return out


def horizontal_slab(b: MeshBuilder, pieces: list[np.ndarray], z0: float, z1: float, mat: Material) -> None:
    """Top and bottom faces of a slab made of convex pieces (no side faces, no obstacle)."""
    for q in pieces:
        k = len(q)
        fan = np.array([[0, i, i + 1] for i in range(1, k - 1)])
        b.add(np.column_stack([q, np.full(k, z1)]), fan, mat)
        b.add(np.column_stack([q, np.full(k, z0)]), fan[:, ::-1], mat)
