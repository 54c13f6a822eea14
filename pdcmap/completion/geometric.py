"""Geometry-first completion: room planes, hole normals and a normal-guided solve.

The method ``geometry`` (:class:`GeometryCompletion`) completes a depth image without
anything learned, so it does not depend on the scene generator a network was trained on:

1. Normals: plane fits to the raw depth on measured pixels
   (:func:`~pdcmap.completion.geometry.depth_normals`); in the holes, the room's boundary
   planes (floor, ceiling, walls; :func:`~pdcmap.completion.geometry.room_planes`) grown
   over pixels of their colour, an end wall inferred where the floor ends, walls facing
   the camera in far holes, elsewhere the nearest plane fit (:func:`hole_normals`).
2. Depth: the normal-guided least-squares solve of :mod:`pdcmap.completion.solve`, with
   the boundary plane's depth as a prior where a hole pixel was given one, pairs across
   occlusion boundaries (depth jumps of the raw depth) weighted down, on the frame
   reduced 2x (at 320 pixels wide); thin holes take the nearest measurement; the result
   is capped by the first boundary depth (an upper bound of the true depth) and by a
   multiple of the frame's far depth.
3. Sigma: grows with the distance to the nearest measurement, with the disagreement
   between the solve and the nearest-valid fill, and with the gap to the upper bound
   where the truth may lie beyond the sensor's range (:class:`GeometrySigma`).

:meth:`GeometryCompletion.complete_detailed` also says which rule filled each pixel
(:class:`GeometryResult`, codes :data:`THIN` ... :data:`FREE`); the ``hybrid`` method
(:mod:`pdcmap.completion.hybrid`) chooses by it.

Settings and results on held-out data: the model card (``pdcmap/models/default.md``,
"Geometry-first completion").

The method needs the frame's intrinsics and camera pose (for gravity); it takes them as
keyword arguments of :meth:`GeometryCompletion.complete` (see
:func:`pdcmap.completion.methods.complete_many`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from pdcmap.completion.baselines import check_depth_input
from pdcmap.completion.geometry import (CEILING, FLOOR, WALL, Plane, PlaneSearch, _horizontal_basis,
                                        as_intrinsics_tuple, back_project, depth_normals, first_boundary_depth,
                                        pixel_rays, room_planes, valid_depth)
from pdcmap.completion.solve import (SolveSettings, block_reduce_depth, reduced_intrinsics, solve_holes,
                                     upsample_holes)
from pdcmap.completion.names import GEOMETRY
from pdcmap.data.frame import Intrinsics
from pdcmap.errors import ConfigError

#: Provenance codes (:attr:`GeometryResult.provenance`): which rule gave a pixel its depth.
MEASURED = 0  #: a measured pixel (its raw depth)
THIN = 1  #: a thin hole (at most ``thin_px`` wide): the nearest measurement
ROOM_PLANE = 2  #: a room plane grown into the hole from measured pixels on its rim (a prior)
END_WALL = 3  #: the end wall inferred where the grown floor or ceiling ends (never measured)
FACING_WALL = 4  #: a far hole without a plane: a wall facing the camera is assumed (a guess)
FREE = 5  #: no plane: the solve continues the nearest plane fits (no prior)
PROVENANCE_NAMES: dict[int, str] = {MEASURED: "measured", THIN: "thin", ROOM_PLANE: "room_plane",
                                    END_WALL: "end_wall", FACING_WALL: "facing_wall", FREE: "free"}


@dataclass(frozen=True)
class HoleNormals:
    """Normals of every pixel of a frame and the boundary plane assigned to each hole pixel.

    Attributes
    ----------
    normals : ndarray, (H, W, 3) float64
        Camera frame, facing the camera; 0 where nothing is known.
    plane : ndarray, (H, W) int16
        Index into ``planes`` of the boundary plane a hole pixel lies on, -1 for none
        (and for measured pixels).
    planes : list of Plane
    boundary_depth : ndarray, (H, W) float64
        Depth at which each ray first meets a boundary (``inf`` for none): an upper bound.
    far : ndarray, (H, W) bool
        Hole pixels without a plane whose nearest measurement is near the frame's
        farthest depth (likely beyond the sensor's range): they get the normal of a wall
        facing the camera.
    labels : ndarray, (H, W) int16
        The boundary plane each measured pixel lies on (:func:`plane_labels`), -1 none.
    end_wall : int
        Index into ``planes`` of the end wall inferred where the floor or ceiling ends
        (no measured pixel lies on it), -1 if none was inferred.
    """

    normals: np.ndarray
    plane: np.ndarray
    planes: list[Plane]
    boundary_depth: np.ndarray
    far: np.ndarray
    labels: np.ndarray
    end_wall: int = -1


def plane_labels(depth: np.ndarray, intrinsics: Intrinsics | tuple, T_WC: np.ndarray, planes: list[Plane],
                 search: PlaneSearch | None = None) -> np.ndarray:
    """Which boundary plane each measured pixel lies on.

    Returns
    -------
    ndarray, (H, W) int16
        Index of the nearest plane within the tolerance of
        :class:`~pdcmap.completion.geometry.PlaneSearch` (grows with the square of the
        depth), -1 where none or unmeasured.
    """
    search = search or PlaneSearch()
    depth = np.asarray(depth, dtype=np.float64)
    valid = valid_depth(depth)
    labels = np.full(depth.shape, -1, dtype=np.int16)
    if not planes or not valid.any():
        return labels
    T_WC = np.asarray(T_WC, dtype=np.float64)
    pts_c = back_project(depth, intrinsics)[valid]
    pts = pts_c @ T_WC[:3, :3].T + T_WC[:3, 3]
    tolerance = search.tolerance_m + search.tolerance_per_m2 * pts_c[:, 2] ** 2
    distance = np.abs(np.stack([p.signed_distance(pts) for p in planes], axis=1))
    best = np.argmin(distance, axis=1)
    on = distance[np.arange(len(best)), best] < tolerance
    labels[valid] = np.where(on, best, -1)
    return labels


def hole_normals(depth: np.ndarray, intrinsics: Intrinsics | tuple, T_WC: np.ndarray,
                 rgb: np.ndarray | None = None, up: tuple[float, float, float] = (0.0, 0.0, 1.0),
                 min_rim_pixels: int = 5, rim_px: int = 4, colour_std: float = 2.0, colour_floor: float = 8.0,
                 colour_blur_px: float = 1.5, search: PlaneSearch | None = None, facing_walls: bool = True,
                 far_share: float = 0.8, end_wall: bool = True, max_depth_ratio: float = 2.5,
                 rim_agree: bool = True) -> HoleNormals:
    """Normals of a depth frame, holes included, from its own geometry.

    Measured pixels take their plane fit (:func:`~pdcmap.completion.geometry.depth_normals`;
    where it is undefined, the nearest fit). Hole pixels, in this order:

    1. *Room planes.* Each boundary plane (:func:`~pdcmap.completion.geometry.room_planes`)
       with at least ``min_rim_pixels`` measured pixels on it within ``rim_px`` of a hole
       grows from them into the hole pixels whose ray meets it first and, with ``rgb``,
       whose colour (blurred by ``colour_blur_px``) is within ``colour_std`` standard
       deviations + ``colour_floor`` grey levels of those pixels' mean colour. With
       ``rim_agree`` a hole pixel keeps the plane only if its nearest measured pixel lies
       on it (a hole on an object must not take the floor behind it).
    2. *End wall* (``end_wall``). Where the floor or ceiling grown into the holes ends (the
       median over image columns of its farthest point), a wall perpendicular to the
       room's walls and facing the camera; hole pixels whose ray meets it first take it.
    3. Planes continued beyond ``max_depth_ratio`` x the far depth (99th percentile of
       the measured depth) are dropped.
    4. *Far holes* (``facing_walls``). A remaining hole pixel whose nearest measurement is
       beyond ``far_share`` x the far depth (likely beyond the sensor's range) takes the
       normal of a Manhattan wall facing its ray.
    5. Otherwise the normal of the nearest measured pixel with a plane fit.

    Parameters
    ----------
    depth : ndarray, (H, W)
        Raw depth (m; 0 / NaN = none).
    intrinsics : Intrinsics or (fx, fy, cx, cy)
    T_WC : ndarray, (4, 4)
        Camera-to-world pose.
    rgb : ndarray, (H, W, 3), optional
        Colour image; without it the planes grow regardless of colour.
    up : (3,) float
        World up (against gravity).
    min_rim_pixels, rim_px : int
    colour_std, colour_floor, colour_blur_px : float
    search : PlaneSearch, optional
        Settings of :func:`~pdcmap.completion.geometry.room_planes`.
    facing_walls, end_wall, rim_agree : bool
    far_share, max_depth_ratio : float

    Returns
    -------
    HoleNormals
    """
    depth = np.asarray(depth, dtype=np.float64)
    T_WC = np.asarray(T_WC, dtype=np.float64)
    valid = valid_depth(depth)
    fitted, defined = depth_normals(np.where(valid, depth, 0.0), intrinsics)
    if defined.any():
        _, (rows, cols) = ndimage.distance_transform_edt(~defined, return_indices=True)
        normals = fitted[rows, cols]
    else:
        normals = np.zeros(depth.shape + (3,))
    planes = room_planes(depth, intrinsics, T_WC, up=up, search=search)
    boundary, first = first_boundary_depth(planes, intrinsics, T_WC, depth.shape)
    assigned = np.full(depth.shape, -1, dtype=np.int16)
    labels = np.full(depth.shape, -1, dtype=np.int16)
    holes = ~valid
    far_depth = float(np.percentile(depth[valid], 99)) if valid.any() else 0.0
    k_end = -1
    if planes and holes.any() and valid.any():
        labels = plane_labels(depth, intrinsics, T_WC, planes, search)
        near_hole = valid & ndimage.binary_dilation(holes, iterations=rim_px)
        colour = None if rgb is None else ndimage.gaussian_filter(
            np.asarray(rgb, dtype=np.float32), sigma=(colour_blur_px, colour_blur_px, 0))
        for k in range(len(planes)):
            seeds = near_hole & (labels == k)
            if seeds.sum() < min_rim_pixels:
                continue
            candidates = holes & (first == k)
            if colour is not None:
                mean, std = colour[seeds].mean(axis=0), colour[seeds].std(axis=0)
                candidates &= np.all(np.abs(colour - mean) <= colour_std * std + colour_floor, axis=-1)
            regions, _ = ndimage.label(seeds | candidates)
            seeded = np.unique(regions[seeds])
            grown = candidates & np.isin(regions, seeded[seeded > 0])
            assigned[grown & (assigned < 0)] = k
        if rim_agree:
            # A hole continues the plane of its nearest measurement, not one seen across it.
            _, (rr, cc) = ndimage.distance_transform_edt(holes, return_indices=True)
            assigned[holes & (labels[rr, cc] != assigned)] = -1
        if end_wall:
            wall = _end_wall(planes, assigned, boundary, holes, depth, intrinsics, T_WC, up, fitted, defined,
                             max_depth_ratio * far_depth)
            if wall is not None:
                planes = [*planes, wall]
                boundary, new_first = first_boundary_depth(planes, intrinsics, T_WC, depth.shape)
                k_end = len(planes) - 1
                assigned = np.where(holes & (new_first == k_end), k_end,
                                    np.where(new_first == assigned, assigned, -1)).astype(np.int16)
        # A plane continued far beyond the sensor's range is a guess, not an estimate.
        assigned[boundary > max_depth_ratio * far_depth] = -1
        R = T_WC[:3, :3]
        for k, plane in enumerate(planes):
            normals[assigned == k] = R.T @ plane.normal
    far = np.zeros(depth.shape, dtype=bool)
    if facing_walls and valid.any() and holes.any():
        _, (rr, cc) = ndimage.distance_transform_edt(holes, return_indices=True)
        far = holes & (assigned < 0) & (depth[rr, cc] >= far_share * far_depth)
        if far.any():
            normals[far] = _facing_wall_normals(intrinsics, T_WC, depth.shape, up, planes, fitted, defined)[far]
    normals = np.where(valid[..., None] & defined[..., None], fitted, normals)
    return HoleNormals(normals=normals, plane=assigned, planes=planes, boundary_depth=boundary, far=far, labels=labels,
                       end_wall=k_end)


def _manhattan_directions(planes, up_v, R, fitted, defined) -> list[np.ndarray]:
    """Horizontal world directions of the walls (two perpendicular ones and their
    opposites): from the boundary walls found, else from the wall-like plane fits of the
    measured pixels; empty if neither has any."""
    walls = [p.normal for p in planes if p.kind == WALL]
    if not walls:
        wn = fitted[defined] @ R.T
        wn = wn[np.abs(wn @ up_v) < 0.17]
        if len(wn) < 100:
            return []
        e1, e2 = _horizontal_basis(up_v)
        az = np.mod(4 * np.arctan2(wn @ e2, wn @ e1), 2 * np.pi)  # directions modulo 90 deg
        mean = np.arctan2(np.sin(az).mean(), np.cos(az).mean()) / 4
        walls = [np.cos(mean) * e1 + np.sin(mean) * e2]
    w0 = walls[0] - (walls[0] @ up_v) * up_v
    w0 /= np.linalg.norm(w0)
    w1 = np.cross(up_v, w0)
    return [w0, -w0, w1, -w1]


def _end_wall(planes, assigned, boundary, holes, depth, intrinsics, T_WC, up, fitted, defined,
              max_depth_m: float, percentile: float = 50.0, margin_m: float = 0.3) -> Plane | None:
    """The wall ahead where the floor (or ceiling) seen in the holes ends.

    The floor and ceiling grown into the holes (by colour) stop where another surface
    begins; in a Manhattan room that is a wall perpendicular to the found walls, facing
    the camera. Its offset is the far end (a high percentile) of the grown floor and
    ceiling along the wall direction closest to the camera's forward one; None if no
    floor/ceiling reaches into the holes, a found wall already faces the camera, or the
    grown region does not reach beyond the measured points.
    """
    T_WC = np.asarray(T_WC, dtype=np.float64)
    R, c = T_WC[:3, :3], T_WC[:3, 3]
    up_v = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    directions = _manhattan_directions(planes, up_v, R, fitted, defined)
    forward = R[:, 2] - (R[:, 2] @ up_v) * up_v
    if not directions or np.linalg.norm(forward) < 1e-6:
        return None
    d = max(directions, key=lambda v: float(v @ forward))
    if any(p.kind == WALL and p.normal @ -d > np.cos(np.deg2rad(10.0)) for p in planes):
        return None
    rays = pixel_rays(intrinsics, depth.shape) @ R.T
    extents = []
    for k, plane in enumerate(planes):
        region = holes & (assigned == k)
        if plane.kind in (FLOOR, CEILING) and region.sum() >= 20:
            along = np.full(depth.shape, -np.inf)
            along[region] = (c + boundary[region][:, None] * rays[region]) @ d
            # the crease seen in each column: robust to the floor leaking in a few columns
            per_column = along.max(axis=0)
            extents.append(float(np.percentile(per_column[np.isfinite(per_column)], percentile)))
    if not extents:
        return None
    valid = valid_depth(depth)
    measured = (back_project(depth, intrinsics)[valid] @ R.T + c) @ d
    extent = min(extents)
    if extent <= float(np.percentile(measured, 99.5)) + margin_m or extent - c @ d > max_depth_m:
        return None
    return Plane(normal=-d, offset=float(extent), kind=WALL, support=0)


def _facing_wall_normals(intrinsics, T_WC, shape, up, planes, fitted, defined) -> np.ndarray:
    """Camera-frame normal of a vertical wall facing each pixel's ray (Manhattan world).

    The wall directions are the normals of the boundary walls found and their
    perpendiculars, else those of the measured pixels' wall-like plane fits, else the
    horizontal direction of each ray itself; each pixel takes the direction most nearly
    opposed to its ray's horizontal part.
    """
    R = np.asarray(T_WC, dtype=np.float64)[:3, :3]
    up_v = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    rays = pixel_rays(intrinsics, shape) @ R.T
    flat = rays - (rays @ up_v)[..., None] * up_v
    flat /= np.maximum(np.linalg.norm(flat, axis=-1, keepdims=True), 1e-12)
    directions = _manhattan_directions(planes, up_v, R, fitted, defined)
    if directions:
        candidates = np.stack(directions)
        normal_w = candidates[np.argmin(flat @ candidates.T, axis=-1)]
    else:
        normal_w = -flat
    return normal_w @ R


def occlusion_weight(depth: np.ndarray, jump_rel: float = 0.05, low: float = 0.01,
                     geo: HoleNormals | None = None, intrinsics: Intrinsics | tuple | None = None,
                     T_WC: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel weight for the solve's pairs: ``low`` where depth may jump.

    A measured pixel whose 3x3 neighbourhood spans more than ``jump_rel`` of its depth
    lies on an occlusion boundary: a hole next to it may belong to the surface behind,
    so the solve should not continue the near surface into it. With ``geo`` (and the
    camera), so does a measured pixel next to a hole pixel given a boundary plane when it
    lies more than ``jump_rel`` in front of that plane (a box in front of the wall whose
    shadow is the hole).
    """
    depth = np.asarray(depth, dtype=np.float64)
    valid = valid_depth(depth)
    z = np.where(valid, depth, 0.0)
    hi = ndimage.maximum_filter(z, size=3)
    lo = ndimage.minimum_filter(np.where(valid, z, np.inf), size=3)
    jump = valid & (hi - lo > jump_rel * z)
    if geo is not None and geo.planes and intrinsics is not None and T_WC is not None:
        plane = geo.plane.astype(np.int32)
        padded = np.pad(plane, 1, constant_values=-1)
        R, t = np.asarray(T_WC, dtype=np.float64)[:3, :3], np.asarray(T_WC, dtype=np.float64)[:3, 3]
        directions = pixel_rays(intrinsics, depth.shape) @ R.T
        for k, pl in enumerate(geo.planes):
            towards = directions @ pl.normal
            with np.errstate(divide="ignore", invalid="ignore"):
                plane_z = np.where(towards < -1e-9, -(pl.normal @ t + pl.offset) / towards, np.inf)
            in_front = valid & (z < (1.0 - jump_rel) * plane_z)
            for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                nb = padded[1 + dy:1 + dy + plane.shape[0], 1 + dx:1 + dx + plane.shape[1]]
                jump |= in_front & (nb == k)
    return np.where(jump, low, 1.0)


@dataclass
class GeometrySigma:
    """Standard deviation of the geometry method's depth, in metres.

    On hole pixels ``sigma = scale * (base + k_depth * z^2 + k_distance * d_m
    + k_disagree * |z - z_nearest| + k_gap * (z_upper - z))``, where ``d_m`` is the
    lateral distance in metres at depth ``z`` to the nearest measurement, ``z_nearest``
    the nearest-valid fill and ``z_upper`` the upper bound of the depth (the first
    boundary, at most the method's maximum depth): the wider the room the truth may lie
    in, the larger sigma. ``scale`` is ``scale_plane`` where the pixel lies on a
    supported boundary plane. Measured pixels: ``base + k_depth * z^2``. The coefficients
    are fitted on the held-out dev frames (model card, "Geometry-first completion").
    """

    base: float = 0.005
    k_depth: float = 0.0025
    k_distance: float = 0.15
    k_disagree: float = 0.2
    k_gap: float = 0.6
    scale: float = 1.0
    scale_plane: float = 1.0

    def __call__(self, completed: np.ndarray, valid: np.ndarray, distance_px: np.ndarray, nearest: np.ndarray,
                 on_plane: np.ndarray, focal_px: float, upper: np.ndarray | None = None) -> np.ndarray:
        z = np.asarray(completed, dtype=np.float64)
        sensor = self.base + self.k_depth * z**2
        distance_m = distance_px * z / focal_px
        hole = sensor + self.k_distance * distance_m + self.k_disagree * np.abs(z - nearest)
        if upper is not None:
            hole = hole + self.k_gap * np.maximum(np.where(np.isfinite(upper), upper, z) - z, 0.0)
        hole = hole * np.where(on_plane, self.scale_plane, self.scale)
        return np.where(valid, sensor, hole).astype(np.float32)


@dataclass(frozen=True)
class GeometryResult:
    """A geometry completion with the rule behind each pixel.

    Attributes
    ----------
    depth, sigma : ndarray, (H, W) float32
        What :meth:`GeometryCompletion.complete` returns.
    provenance : ndarray, (H, W) int8
        Which rule filled each pixel: :data:`MEASURED`, :data:`THIN`, :data:`ROOM_PLANE`,
        :data:`END_WALL`, :data:`FACING_WALL` or :data:`FREE` (names in
        :data:`PROVENANCE_NAMES`). On a reduced solve a hole pixel takes the rule of the
        nearest reduced hole pixel.
    capped : ndarray, (H, W) bool
        Hole pixels whose solved depth lay beyond the upper bound (the first room
        boundary along the ray, or the maximum depth) and was clipped to it.
    rim_on_plane : ndarray, (H, W) bool
        Hole pixels whose nearest measured pixel lies on a room boundary plane (floor,
        ceiling or a wall; :func:`plane_labels`), not on an object.
    """

    depth: np.ndarray
    sigma: np.ndarray
    provenance: np.ndarray
    capped: np.ndarray
    rim_on_plane: np.ndarray

    @property
    def supported(self) -> np.ndarray:
        """Hole pixels whose depth rests on measurements: a thin hole or a room plane
        grown from the hole's rim (not an inferred wall or a free continuation)."""
        return (self.provenance == THIN) | (self.provenance == ROOM_PLANE)


def _provenance(valid: np.ndarray, geo: HoleNormals) -> np.ndarray:
    """Provenance codes of a frame solved at its own resolution (no thin holes)."""
    prov = np.full(valid.shape, FREE, dtype=np.int8)
    prov[(geo.plane >= 0) & (geo.plane != geo.end_wall)] = ROOM_PLANE
    if geo.end_wall >= 0:
        prov[geo.plane == geo.end_wall] = END_WALL
    prov[geo.far & (geo.plane < 0)] = FACING_WALL
    prov[valid] = MEASURED
    return prov


def upsample_provenance(coarse: np.ndarray, coarse_hole: np.ndarray, shape: tuple[int, int],
                        factor: int) -> np.ndarray:
    """Codes of a reduced frame at full resolution: each pixel takes the code of the
    nearest reduced hole pixel to its block (the block's own where it is a hole).

    Returns
    -------
    ndarray, ``shape`` int8
    """
    coarse = np.asarray(coarse)
    coarse_hole = np.asarray(coarse_hole, dtype=bool)
    if not coarse_hole.any():
        return np.full(shape, MEASURED, dtype=np.int8)
    _, (rr, cc) = ndimage.distance_transform_edt(~coarse_hole, return_indices=True)
    nearest = coarse[rr, cc]
    hc, wc = coarse.shape
    rows = np.minimum(np.arange(shape[0]) // factor, hc - 1)
    cols = np.minimum(np.arange(shape[1]) // factor, wc - 1)
    return nearest[rows][:, cols].astype(np.int8)


@dataclass
class GeometryConfig:
    """Settings of :class:`GeometryCompletion`.

    Attributes
    ----------
    up : (3,) float
        World up direction in the pose's frame (z for pdcmap data and TUM's motion capture).
    prior_weight : float
        Weight of the boundary plane's depth on a hole pixel assigned to it (relative to
        the normal-tangent term, per pixel; 0 = no plane priors).
    cap : bool
        Cap the depth by the first boundary depth (an upper bound).
    occlusion_jump_rel, occlusion_low : float
        :func:`occlusion_weight`.
    max_depth_ratio : float
        No depth beyond this many times the frame's far depth (99th percentile of the
        measured depth, about the sensor's range); planes continued beyond it are dropped.
    far_share : float
        A hole pixel whose nearest measurement is beyond this share of the far depth is
        *far* (likely beyond the range): a facing-wall normal (``facing_walls``) and, with
        ``far_lower_bound``, no depth below ``far_share`` x the far depth.
    far_lower_bound, facing_walls, end_wall : bool
        See ``far_share`` and :func:`hole_normals`.
    use_colour : bool
        Grow the room planes into the holes only over pixels of the plane's colour
        (``colour_std`` standard deviations + ``colour_floor`` grey levels).
    colour_std, colour_floor : float
    plane_edges : bool
        Also treat measured pixels in front of a hole pixel's plane as occlusion edges
        (:func:`occlusion_weight`; off: on held-out dev it hurt furniture holes).
    far_guess_ratio, far_guess_px : float
        Deep inside a far hole (at least ``far_guess_px`` from a measurement, at 320
        wide) no depth below ``far_guess_ratio`` x the far depth; 0 = off (the default:
        on held-out dev it helped range holes and hurt the others, and it errs far).
    gap_px : float
        Hole pixels this far from a measurement (at 320 wide) count the gap to their
        upper bound in sigma, as far ones do (:class:`GeometrySigma`).
    thin_px : float
        Holes at most this wide take the nearest measurement.
    solve_factor : int
        The method runs on the frame reduced this many times at 320 pixels width (scaled
        with the width: 4 at 640); 1 = full resolution.
    solve : SolveSettings
    sigma : GeometrySigma
    """

    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    prior_weight: float = 0.03
    cap: bool = True
    max_depth_ratio: float = 2.5
    far_share: float = 0.8
    far_lower_bound: bool = True
    facing_walls: bool = True
    use_colour: bool = True
    end_wall: bool = True
    plane_edges: bool = False
    rim_agree: bool = True
    colour_std: float = 2.0
    colour_floor: float = 8.0
    occlusion_jump_rel: float = 0.05
    occlusion_low: float = 0.01
    solve_factor: int = 2
    thin_px: float = 5.0
    far_guess_ratio: float = 0.0
    gap_px: float = 8.0
    far_guess_px: float = 8.0
    solve: SolveSettings = field(default_factory=SolveSettings)
    sigma: GeometrySigma = field(default_factory=GeometrySigma)


class GeometryCompletion:
    """The ``geometry`` completion method (module docstring); needs intrinsics and pose.

    Parameters
    ----------
    config : GeometryConfig, optional
    """

    name = GEOMETRY
    #: :func:`pdcmap.completion.methods.complete_many` passes ``intrinsics=`` and ``T_WC=``.
    needs_geometry = True

    def __init__(self, config: GeometryConfig | None = None):
        self.config = config if config is not None else GeometryConfig()

    def complete(self, rgb: np.ndarray | None, depth: np.ndarray, intrinsics: Intrinsics | tuple | None = None,
                 T_WC: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Complete one depth image.

        Parameters
        ----------
        rgb : ndarray, (H, W, 3) uint8, or None
            Colour image (grows the room planes over pixels of their colour).
        depth : ndarray, (H, W)
            Raw depth in metres; 0 or NaN = no measurement.
        intrinsics : Intrinsics or (fx, fy, cx, cy)
            Required.
        T_WC : ndarray, (4, 4)
            Camera-to-world pose; required (gravity is ``config.up`` in its world frame).

        Returns
        -------
        depth_completed, sigma : ndarray, (H, W) float32

        Raises
        ------
        ConfigError
            Without intrinsics or pose.
        ValueError
            For a bad image or pose shape.
        """
        result = self.complete_detailed(rgb, depth, intrinsics, T_WC)
        return result.depth, result.sigma

    def complete_detailed(self, rgb: np.ndarray | None, depth: np.ndarray,
                          intrinsics: Intrinsics | tuple | None = None,
                          T_WC: np.ndarray | None = None) -> GeometryResult:
        """:meth:`complete`, with the rule that filled each pixel (:class:`GeometryResult`).

        Parameters and errors as :meth:`complete`.
        """
        if intrinsics is None or T_WC is None:
            missing = " and ".join(n for n, v in (("intrinsics", intrinsics), ("T_WC", T_WC)) if v is None)
            raise ConfigError(f"the completion method {GEOMETRY!r} needs the frame's {missing} (camera "
                              f"intrinsics and camera-to-world pose); pass them as keyword arguments")
        T_WC = np.asarray(T_WC, dtype=np.float64)
        if T_WC.shape != (4, 4) or not np.all(np.isfinite(T_WC)):
            raise ValueError(f"T_WC must be a finite 4x4 pose, got shape {T_WC.shape}")
        depth = check_depth_input(rgb, depth)
        valid = depth > 0
        if not valid.any():
            none = np.zeros(depth.shape, bool)
            return GeometryResult(np.zeros_like(depth), np.full(depth.shape, np.inf, np.float32),
                                  np.full(depth.shape, FREE, np.int8), none, none)
        h, w = depth.shape
        factor = max(1, int(round(self.config.solve_factor * w / 320.0)))
        coarse_depth = block_reduce_depth(depth, factor) if factor > 1 and h >= 4 * factor and w >= 4 * factor else None
        if coarse_depth is None or not (coarse_depth > 0).any():
            z, sigma, prov, capped, rim = self._complete(rgb, depth, intrinsics, T_WC)
            return GeometryResult(z.astype(np.float32), sigma, prov, capped, rim)
        # The whole method runs on the frame reduced `factor` times; the holes take its
        # result interpolated from the coarse holes, measured pixels keep their depth.
        coarse_rgb = None
        if rgb is not None:
            hb, wb = h // factor * factor, w // factor * factor
            coarse_rgb = np.asarray(rgb, dtype=np.float32)[:hb, :wb].reshape(
                hb // factor, factor, wb // factor, factor, -1).mean(axis=(1, 3))
        zc, sc, pc, cc, rc = self._complete(coarse_rgb, coarse_depth, reduced_intrinsics(intrinsics, factor), T_WC)
        hole = coarse_depth == 0
        z = np.where(valid, depth, upsample_holes(zc, hole, (h, w), factor))
        prov = np.where(valid, MEASURED, upsample_provenance(pc, hole, (h, w), factor)).astype(np.int8)
        capped = ~valid & upsample_provenance(cc.astype(np.int8), hole, (h, w), factor).astype(bool)
        rim = ~valid & upsample_provenance(rc.astype(np.int8), hole, (h, w), factor).astype(bool)
        if self.config.thin_px > 0:
            # Holes a pixel or two wide (edge bands, speckle) are finer than the coarse
            # grid: they take the nearest measurement.
            distance, (rows, cols) = ndimage.distance_transform_edt(~valid, return_indices=True)
            thin = ~valid & (ndimage.grey_dilation(np.where(valid, 0.0, distance), size=(3, 3)) <= self.config.thin_px)
            z = np.where(thin, depth[rows, cols], z)
            prov[thin] = THIN
            capped &= ~thin
        sigma_holes = upsample_holes(np.where(np.isfinite(sc), sc, 0.0), hole, (h, w), factor)
        sensor = self.config.sigma.base + self.config.sigma.k_depth * z.astype(np.float64) ** 2
        sigma = np.where(valid, sensor, np.maximum(sigma_holes, sensor))
        return GeometryResult(z.astype(np.float32), sigma.astype(np.float32), prov, capped, rim)

    def _complete(self, rgb: np.ndarray | None, depth: np.ndarray, intrinsics: Intrinsics | tuple,
                  T_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The method at the resolution it is given: ``(depth float64, sigma float32,
        provenance int8, capped bool, rim_on_plane bool)``."""
        cfg = self.config
        depth = np.asarray(depth, dtype=np.float64)
        valid = depth > 0
        distance, (rows, cols) = ndimage.distance_transform_edt(~valid, return_indices=True)
        nearest = depth[rows, cols]
        geo = self.hole_normals(rgb, depth, intrinsics, T_WC)
        on_plane = geo.plane >= 0
        prior = np.where(on_plane, geo.boundary_depth, np.nan)
        weight = self.solve_weight(depth, geo, intrinsics, T_WC)
        z = solve_holes(depth, geo.normals, intrinsics, weight=weight, prior=prior,
                        prior_weight=np.where(on_plane, cfg.prior_weight, 0.0), init=nearest, settings=cfg.solve)
        z = np.where(~np.isfinite(z) | (z <= 0), nearest, z)
        far_depth = float(np.percentile(depth[valid], 99))
        lower = np.where(geo.far & cfg.far_lower_bound, cfg.far_share * far_depth, float(depth[valid].min()) * 0.5)
        if cfg.far_guess_ratio > 0:
            # deep inside a far hole the surface lies beyond the range: at least this far
            deep = geo.far & (distance >= cfg.far_guess_px * depth.shape[1] / 320.0)
            lower = np.where(deep, np.maximum(lower, cfg.far_guess_ratio * far_depth), lower)
        max_depth = cfg.max_depth_ratio * far_depth
        upper = np.minimum(geo.boundary_depth, max_depth) if cfg.cap else np.full(z.shape, max_depth)
        upper = np.maximum(upper, lower)
        capped = ~valid & (z > upper)
        z = np.where(valid, depth, np.clip(z, lower, upper))
        fx = as_intrinsics_tuple(intrinsics)[0]
        # the bound's gap counts where the truth may lie beyond the sensor's range
        beyond = geo.far | (z >= cfg.far_share * far_depth)
        if cfg.gap_px > 0:  # deep inside a large hole the truth may lie beyond, too
            beyond |= ~valid & (distance >= cfg.gap_px * depth.shape[1] / 320.0)
        sigma = cfg.sigma(z, valid, distance, nearest, on_plane, fx, np.where(beyond, upper, z))
        rim_on_plane = ~valid & (geo.labels[rows, cols] >= 0)
        return z, sigma, _provenance(valid, geo), capped, rim_on_plane

    def solve_weight(self, depth: np.ndarray, geo: HoleNormals, intrinsics: Intrinsics | tuple,
                     T_WC: np.ndarray) -> np.ndarray:
        """The solve's per-pixel pair weight (:func:`occlusion_weight` with the settings of
        ``config``): low where the depth may jump, so no surface is continued across."""
        cfg = self.config
        return occlusion_weight(depth, cfg.occlusion_jump_rel, cfg.occlusion_low,
                                geo if cfg.plane_edges else None, intrinsics, T_WC)

    def hole_normals(self, rgb: np.ndarray | None, depth: np.ndarray, intrinsics: Intrinsics | tuple,
                     T_WC: np.ndarray) -> HoleNormals:
        """The normals and planes this method solves with (:func:`hole_normals` with the
        settings of ``config``)."""
        cfg = self.config
        return hole_normals(depth, intrinsics, T_WC, rgb=rgb if cfg.use_colour else None, up=cfg.up,
                            colour_std=cfg.colour_std, colour_floor=cfg.colour_floor, facing_walls=cfg.facing_walls,
                            far_share=cfg.far_share, end_wall=cfg.end_wall, max_depth_ratio=cfg.max_depth_ratio,
                            rim_agree=cfg.rim_agree)

    def __repr__(self) -> str:
        return f"GeometryCompletion({self.config})"
