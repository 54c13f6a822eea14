"""Geometry of one depth frame: rays, normals and the room's boundary planes.

Indoors, most pixels a depth camera misses at range lie on the floor, the ceiling or the
walls. With gravity known from the pose these are horizontal planes (the floor below the
camera, the ceiling above) and vertical ones (walls). :func:`room_planes` finds them among
the frame's measured points; a plane is kept as a *boundary* only if (almost) no measured
point lies behind it. The space the camera sees is then inside the intersection of the
boundaries' half-spaces, so the first boundary a pixel's ray meets
(:func:`first_boundary_depth`) bounds its true depth from above: furniture can only come
nearer, and where the ray meets the room's shell the bound is the depth itself. Normals
and boundaries are local properties of surfaces, so unlike learned depth they do not
depend on the scene generator a network was trained on (DESIGN.md §2.5).

Conventions: camera frame x right, y down, z forward; ``T_WC`` camera-to-world; depth is
the camera-frame z in metres with 0 or NaN for no measurement; ``intrinsics`` is
``(fx, fy, cx, cy)`` in pixels; a plane is ``n . x + d = 0`` in the world frame with the
camera on its positive side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from pdcmap._numba import njit
from pdcmap.data.frame import Intrinsics

#: Plane kinds of :class:`Plane`.
FLOOR, CEILING, WALL = "floor", "ceiling", "wall"
#: Cosine of the most oblique view (85 deg) at which a fitted normal is believed.
MIN_COS_VIEW = float(np.cos(np.deg2rad(85.0)))


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . x + offset = 0`` (world frame, metres), camera on the positive side.

    Attributes
    ----------
    normal : ndarray, (3,) float64
        Unit normal, pointing towards the camera.
    offset : float
        Metres.
    kind : str
        ``"floor"``, ``"ceiling"`` or ``"wall"``.
    support : int
        Measured points (of the subsampled frame) within tolerance of the plane.
    """

    normal: np.ndarray
    offset: float
    kind: str
    support: int

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (m) of ``points (..., 3)``: positive on the camera's side."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset


@dataclass(frozen=True)
class PlaneSearch:
    """Settings of :func:`room_planes`.

    Attributes
    ----------
    max_points : int
        Measured points used (the frame is subsampled on a regular grid to about this many).
    angle_deg : float
        A point's normal within this angle of the vertical makes it a floor/ceiling
        candidate, within this angle of the horizontal a wall candidate.
    height_bin_m, offset_bin_m : float
        Histogram bins of heights (horizontal planes) and wall offsets.
    azimuth_bin_deg : float
        Histogram bin of wall directions.
    min_share : float
        A plane needs at least this share of the measured points (and ``min_points``).
    min_points : int
    tolerance_m, tolerance_per_m2 : float
        A point is on a plane within ``tolerance_m + tolerance_per_m2 * z^2`` (Kinect-like
        noise grows with the square of the depth z).
    max_behind_share : float
        A boundary plane has at most this share of the measured points behind it
        (beyond the tolerance): noise and thin clutter, not a room beyond.
    max_planes : int
        At most this many planes of each kind.
    """

    max_points: int = 20_000
    angle_deg: float = 10.0
    height_bin_m: float = 0.02
    offset_bin_m: float = 0.04
    azimuth_bin_deg: float = 2.0
    min_share: float = 0.01
    min_points: int = 60
    tolerance_m: float = 0.03
    tolerance_per_m2: float = 0.01
    max_behind_share: float = 0.003
    max_planes: int = 6


def as_intrinsics_tuple(intrinsics: Intrinsics | tuple) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` of an :class:`Intrinsics` or of a 4-tuple."""
    if isinstance(intrinsics, Intrinsics):
        return intrinsics.as_tuple()
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    return fx, fy, cx, cy


def pixel_rays(intrinsics: Intrinsics | tuple, shape: tuple[int, int]) -> np.ndarray:
    """Camera-frame ray of every pixel, scaled to unit z: ``(H, W, 3)`` float64.

    A point at depth ``z`` on pixel ``(v, u)``'s ray is ``z * rays[v, u]``.
    """
    fx, fy, cx, cy = as_intrinsics_tuple(intrinsics)
    h, w = shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Pixels with a measurement (finite and > 0)."""
    depth = np.asarray(depth)
    return np.isfinite(depth) & (depth > 0)


def back_project(depth: np.ndarray, intrinsics: Intrinsics | tuple) -> np.ndarray:
    """Camera-frame points ``(H, W, 3)`` (m) of a depth image; 0 where depth is invalid."""
    depth = np.asarray(depth, dtype=np.float64)
    z = np.where(valid_depth(depth), depth, 0.0)
    return pixel_rays(intrinsics, depth.shape) * z[..., None]


def depth_normals(depth: np.ndarray, intrinsics: Intrinsics | tuple, window: int = 5,
                  flatness_m: float = 0.01, flatness_per_m2: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Unit surface normals of a depth image by a plane fit to each pixel's neighbourhood.

    The normal is the direction of least spread (smallest eigenvector of the covariance)
    of the measured points in a ``window`` x ``window`` neighbourhood: a fit rather than
    a finite difference, because depth cameras quantise depth in steps that grow with
    the square of the range.

    Parameters
    ----------
    depth : ndarray, (H, W)
        Metres; 0 or NaN = no measurement.
    intrinsics : Intrinsics or (fx, fy, cx, cy)
    window : int
        Odd neighbourhood size in pixels.
    flatness_m, flatness_per_m2 : float
        A neighbourhood whose points spread off their plane by more than
        ``flatness_m + flatness_per_m2 * z^2`` (standard deviation, m) is not one flat
        surface (a depth edge, or clutter) and the pixel gets no normal.

    Returns
    -------
    normals : ndarray, (H, W, 3) float64
        Camera frame, facing the camera; 0 where undefined.
    defined : ndarray, (H, W) bool
        Measured pixels whose neighbourhood is mostly measured and on one surface.
    """
    depth = np.asarray(depth, dtype=np.float64)
    valid = valid_depth(depth)
    z = np.where(valid, depth, 0.0)
    points = back_project(depth, intrinsics)
    weight = valid.astype(np.float64)
    count = ndimage.uniform_filter(weight, window, mode="constant")
    mean = np.stack([ndimage.uniform_filter(points[..., i], window, mode="constant") for i in range(3)], -1)
    second = np.empty(depth.shape + (3, 3))
    for i in range(3):
        for j in range(i, 3):
            second[..., i, j] = second[..., j, i] = ndimage.uniform_filter(
                points[..., i] * points[..., j], window, mode="constant")
    safe = np.where(count > 0, count, 1.0)
    mean /= safe[..., None]
    cov = second / safe[..., None, None] - mean[..., :, None] * mean[..., None, :]
    candidates = valid & (count >= 0.6)
    normals = np.zeros(depth.shape + (3,))
    defined = np.zeros(depth.shape, dtype=bool)
    if candidates.any():
        n, variance = smallest_eigenvectors(cov[candidates])
        spread = np.sqrt(np.maximum(variance, 0.0))
        flat = spread <= flatness_m + flatness_per_m2 * z[candidates] ** 2
        p = points[candidates]
        along = np.einsum("ij,ij->i", n, p)
        n[along > 0] *= -1.0
        # Two parallel surfaces at different depths also look flat to a small window,
        # with a "normal" across the line of sight; no sensor measures surfaces seen
        # that obliquely, so such a fit is an edge.
        flat &= np.abs(along) >= MIN_COS_VIEW * np.linalg.norm(p, axis=1)
        normals[candidates] = np.where(flat[:, None], n, 0.0)
        defined[candidates] = flat
    return normals, defined


@njit(cache=True)
def _smallest_eigenvectors(cov: np.ndarray, out: np.ndarray, variance: np.ndarray) -> None:
    for i in range(cov.shape[0]):
        a00, a01, a02 = cov[i, 0, 0], cov[i, 0, 1], cov[i, 0, 2]
        a11, a12, a22 = cov[i, 1, 1], cov[i, 1, 2], cov[i, 2, 2]
        q = (a00 + a11 + a22) / 3.0
        p1 = a01 * a01 + a02 * a02 + a12 * a12
        p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
        p = np.sqrt(p2 / 6.0)
        if p <= 1e-300:
            out[i, 0], out[i, 1], out[i, 2] = 0.0, 0.0, 1.0
            variance[i] = a22
            continue
        b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
        b01, b02, b12 = a01 / p, a02 / p, a12 / p
        r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
        r = min(1.0, max(-1.0, r))
        lam = q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0 * np.pi / 3.0)  # the smallest eigenvalue
        # the eigenvector is orthogonal to the rows of (A - lam I): their largest cross product
        m00, m11, m22 = a00 - lam, a11 - lam, a22 - lam
        best = -1.0
        vx = vy = vz = 0.0
        for k in range(3):
            if k == 0:
                ux, uy, uz, wx, wy, wz = m00, a01, a02, a01, m11, a12
            elif k == 1:
                ux, uy, uz, wx, wy, wz = m00, a01, a02, a02, a12, m22
            else:
                ux, uy, uz, wx, wy, wz = a01, m11, a12, a02, a12, m22
            cx, cy, cz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
            nn = cx * cx + cy * cy + cz * cz
            if nn > best:
                best, vx, vy, vz = nn, cx, cy, cz
        if best <= 0.0:
            vx, vy, vz, best = 0.0, 0.0, 1.0, 1.0
        norm = np.sqrt(best)
        vx, vy, vz = vx / norm, vy / norm, vz / norm
        out[i, 0], out[i, 1], out[i, 2] = vx, vy, vz
        variance[i] = (vx * (a00 * vx + a01 * vy + a02 * vz) + vy * (a01 * vx + a11 * vy + a12 * vz)
                       + vz * (a02 * vx + a12 * vy + a22 * vz))


def smallest_eigenvectors(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit eigenvector of the smallest eigenvalue of each symmetric 3x3 matrix.

    Closed form (the trigonometric solution of the characteristic cubic, then the
    largest cross product of two rows of ``A - lambda I``): a plane fit per pixel at
    several times the speed of :func:`numpy.linalg.eigh`.

    Parameters
    ----------
    cov : ndarray, (N, 3, 3)
        Symmetric matrices (covariances).

    Returns
    -------
    vectors : ndarray, (N, 3) float64
        Unit vectors (sign arbitrary).
    variance : ndarray, (N,) float64
        ``v^T A v``: the spread along the vector (the smallest eigenvalue).
    """
    cov = np.ascontiguousarray(cov, dtype=np.float64)
    if cov.ndim != 3 or cov.shape[1:] != (3, 3):
        raise ValueError(f"cov must be (N, 3, 3), got {cov.shape}")
    out = np.empty((cov.shape[0], 3))
    variance = np.empty(cov.shape[0])
    _smallest_eigenvectors(cov, out, variance)
    return out, variance


def _histogram_peaks(values: np.ndarray, bin_width: float, min_count: float, separation: float,
                     max_peaks: int, periodic: float | None = None) -> list[float]:
    """Centres of the strongest bins of a 3-bin smoothed histogram, at least
    ``separation`` apart (on a circle of circumference ``periodic`` if given)."""
    if len(values) == 0:
        return []
    if periodic is None:
        lo = values.min() - bin_width
        n_bins = int(np.ceil((values.max() + bin_width - lo) / bin_width)) + 1
        counts = np.bincount(((values - lo) / bin_width).astype(np.int64), minlength=n_bins)
        smooth = np.convolve(counts, np.ones(3), mode="same")
    else:
        lo = 0.0
        n_bins = max(int(round(periodic / bin_width)), 3)
        bin_width = periodic / n_bins
        counts = np.bincount((np.mod(values, periodic) / bin_width).astype(np.int64) % n_bins, minlength=n_bins)
        smooth = counts + np.roll(counts, 1) + np.roll(counts, -1)
    peaks: list[float] = []
    for k in np.argsort(smooth, kind="stable")[::-1]:
        if smooth[k] < min_count or len(peaks) >= max_peaks:
            break
        centre = lo + (k + 0.5) * bin_width
        if periodic is None:
            far = all(abs(centre - p) >= separation for p in peaks)
        else:
            far = all(abs((centre - p + periodic / 2) % periodic - periodic / 2) >= separation for p in peaks)
        if far:
            peaks.append(centre)
    return peaks


def _horizontal_basis(up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(up, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def room_planes(depth: np.ndarray, intrinsics: Intrinsics | tuple, T_WC: np.ndarray,
                up: tuple[float, float, float] = (0.0, 0.0, 1.0),
                search: PlaneSearch | None = None) -> list[Plane]:
    """The room's boundary planes seen in one frame: floor, ceiling and walls.

    Parameters
    ----------
    depth : ndarray, (H, W)
        Raw depth in metres (0 / NaN = no measurement).
    intrinsics : Intrinsics or (fx, fy, cx, cy)
    T_WC : ndarray, (4, 4)
        Camera-to-world pose; the world's ``up`` is opposite to gravity.
    up : (3,) float
        World up direction (z for pdcmap's synthetic data and TUM's motion capture).
    search : PlaneSearch, optional

    Returns
    -------
    list of Plane
        Horizontal planes with many measured points whose normals are vertical, and
        vertical planes with many points whose normals are horizontal (found by
        histograms of height, wall direction and wall offset), kept only if at most
        ``max_behind_share`` of the measured points lie behind them.
    """
    search = search or PlaneSearch()
    depth = np.asarray(depth, dtype=np.float64)
    T_WC = np.asarray(T_WC, dtype=np.float64)
    fx, fy, cx, cy = as_intrinsics_tuple(intrinsics)
    n_valid = int(valid_depth(depth).sum())
    if n_valid < search.min_points:
        return []
    stride = max(1, int(np.ceil(np.sqrt(n_valid / search.max_points))))
    sub = depth[::stride, ::stride]  # pixel (i, j) here is pixel (stride i, stride j) there
    sub_intr = (fx / stride, fy / stride, cx / stride, cy / stride)
    normals_c, defined = depth_normals(sub, sub_intr)
    valid = valid_depth(sub)
    points_c = back_project(sub, sub_intr)[valid]
    R, t = T_WC[:3, :3], T_WC[:3, 3]
    points = points_c @ R.T + t
    normals = normals_c[valid] @ R.T
    defined = defined[valid]
    tolerance = search.tolerance_m + search.tolerance_per_m2 * points_c[:, 2] ** 2
    up_v = np.asarray(up, dtype=np.float64)
    up_v = up_v / np.linalg.norm(up_v)
    min_count = max(search.min_points, search.min_share * len(points))
    sin_a, cos_a = np.sin(np.deg2rad(search.angle_deg)), np.cos(np.deg2rad(search.angle_deg))
    vertical_normal = np.abs(normals @ up_v)

    candidates: list[tuple[np.ndarray, float, str]] = []
    height = points @ up_v
    camera_height = float(t @ up_v)
    horizontal = defined & (vertical_normal > cos_a)
    for h in _histogram_peaks(height[horizontal], search.height_bin_m, min_count, 0.1, search.max_planes):
        near = horizontal & (np.abs(height - h) < 1.5 * search.height_bin_m)
        h = float(np.median(height[near])) if near.any() else h
        below = h < camera_height
        n = up_v if below else -up_v
        candidates.append((n, float(-n @ (up_v * h)), FLOOR if below else CEILING))

    walls = defined & (vertical_normal < sin_a)
    if walls.sum() >= min_count:
        e1, e2 = _horizontal_basis(up_v)
        wn, wp = normals[walls], points[walls]
        azimuth = np.arctan2(wn @ e2, wn @ e1)
        bin_az = np.deg2rad(search.azimuth_bin_deg)
        for az in _histogram_peaks(azimuth, bin_az, min_count, 4 * bin_az, search.max_planes, periodic=2 * np.pi):
            direction = np.cos(az) * e1 + np.sin(az) * e2
            along = np.abs((azimuth - az + np.pi) % (2 * np.pi) - np.pi) < 3 * bin_az
            rho = wp[along] @ direction
            for r0 in _histogram_peaks(rho, search.offset_bin_m, min_count, 0.3, search.max_planes):
                near = np.abs(rho - r0) < 1.5 * search.offset_bin_m
                n, d = _fit_vertical_plane(wp[along][near], direction, up_v)
                candidates.append((n, d, WALL))

    planes = []
    for n, d, kind in candidates:
        if n @ t + d < 0:
            n, d = -n, -d
        s = points @ n + d
        support = int((np.abs(s) < tolerance).sum())
        behind = float(np.mean(s < -tolerance))
        if support >= min_count and behind <= search.max_behind_share:
            planes.append(Plane(normal=n, offset=float(d), kind=kind, support=support))
    return planes


def _fit_vertical_plane(points: np.ndarray, direction: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares vertical plane through ``points``: its normal is the horizontal
    direction of least spread (close to ``direction``)."""
    flat = points - np.outer(points @ up, up)
    centre = flat.mean(axis=0)
    e1, e2 = _horizontal_basis(up)
    xy = np.stack([(flat - centre) @ e1, (flat - centre) @ e2], axis=1)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    n = vt[-1, 0] * e1 + vt[-1, 1] * e2
    if n @ direction < 0:
        n = -n
    return n, float(-n @ centre)


def first_boundary_depth(planes: list[Plane], intrinsics: Intrinsics | tuple, T_WC: np.ndarray,
                         shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Depth at which each pixel's ray first meets a boundary plane.

    Parameters
    ----------
    planes : list of Plane
        From :func:`room_planes` (camera on their positive side).
    intrinsics : Intrinsics or (fx, fy, cx, cy)
    T_WC : ndarray, (4, 4)
    shape : (H, W)

    Returns
    -------
    depth : ndarray, (H, W) float64
        Camera-frame z (m) of the first boundary along the ray; ``inf`` where the ray
        meets none (it runs parallel to, or away from, every plane).
    index : ndarray, (H, W) int16
        Which plane (index into ``planes``), -1 where none.
    """
    T_WC = np.asarray(T_WC, dtype=np.float64)
    R, t = T_WC[:3, :3], T_WC[:3, 3]
    directions = pixel_rays(intrinsics, shape) @ R.T  # world direction per unit camera z
    best = np.full(shape, np.inf)
    index = np.full(shape, -1, dtype=np.int16)
    for k, plane in enumerate(planes):
        towards = directions @ plane.normal
        height = float(plane.normal @ t + plane.offset)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(towards < -1e-9, -height / towards, np.inf)
        nearer = z < best
        best = np.where(nearer, z, best)
        index[nearer] = k
    return best, index
