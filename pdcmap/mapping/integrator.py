"""Integration of one depth frame into the octree (DESIGN.md §3.2-3.4).

Per frame:

1. :func:`prepare_frame` cleans the inputs into one packed (depth, 1 / (3 sigma)) image
   (invalid pixels -> depth 0, free-space-only pixels -> negative second value);
   :func:`pdcmap.mapping.pyramid.build_pyramid_packed` pools it.
2. :func:`classify_octants` (one pass per level, top-down from the root, parallel for
   long work lists) labels each octant SKIP, FREE, SPLIT or FRONT against the pooled
   depth of its image footprint (:func:`classify_box_nb`). Split octants' children
   form the next level's work list; at block level they are integrated voxel by voxel.
3. :func:`apply_free` integrates FREE octants in bulk: one update of the node value and
   of every node and block already below it. The FREE test guarantees that every voxel
   centre inside would have received l_min, so bulk integration equals voxel-by-voxel
   integration exactly.
4. :func:`allocate_blocks` finds or creates the blocks; :func:`integrate_blocks`
   (parallel over blocks) picks each block's scale, classifies its eight half-block
   sub-cubes the same way (skip / all l_min / cell by cell), updates cells with the
   inverse sensor model and recomputes the block's summary.
5. :func:`finish_frame` drops new blocks nothing reached, then recomputes summaries
   bottom-up along the traversed octants, pruning saturated free space.

**Bounded free-space-only evidence** (``SensorConfig.free_only_cap`` K > 0): every
update from a free-space-only pixel is counted in the cell (or node value) it reaches,
and a cell that has taken K of them takes no more; sensor pixels update as always. The
per-cell model knows each update's pixel. The bulk paths do not, so the pyramid tells
them which footprints hold free-only pixels (:data:`~pdcmap.mapping.pyramid.HAS_FREE_ONLY`,
:data:`~pdcmap.mapping.pyramid.HAS_SENSOR`): a FREE octant or sub-cube over free-only
pixels alone is integrated in bulk as counted (:data:`FREE_COUNTED`), one over sensor
pixels alone as before, and one over both is demoted to FRONT: above blocks it is split
(so bulk free space stops at the image borders between sensor and free-only pixels),
inside blocks its 2^3-cell groups are counted or not by their centre pixel
(:func:`_free_pairs`; cell by cell without coarse free-space integration). The sensor
overrides: the first occupied update (l > 0) of a sensor pixel to a cell with free-only
evidence restarts the cell from that update (its earlier evidence is dropped), and any
occupied sensor update closes the cell to free-only pixels
(:data:`~pdcmap.mapping.octree.FO_CLOSED`). With K = 0 none of this runs.

With ``free_space_integration_level`` 0 the result equals the dense reference
integrator voxel for voxel. With coarse free-space integration (>= 1, the default),
FRONT regions (wholly in front of the surface but over a partly valid footprint, e.g.
speckled dropouts) are integrated in 2^3-voxel groups that share their centre's pixel,
as a block at scale 1 would be (DESIGN §3.4: "blocks integrated only as free may stay
at scale 1"); this gives free space, never occupancy, and only next to valid pixels.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from pdcmap._numba import njit, prange
from pdcmap.mapping import octree as ot
from pdcmap.mapping.camera import Camera, intrinsics_tuple, pose_world_to_camera
from pdcmap.mapping.octree import (BK_MAX, BK_MIN, BK_NODE, BK_SCALE, BK_UNOBS, BK_X, BK_Y, BK_Z,
                                   BLOCK_LEVEL, FO_CLOSED, M_FO_CAP, ND_BLOCK, ND_FO, ND_LEVEL, ND_MASK, ND_MAX,
                                   ND_MIN, ND_O, ND_UNOBS, ND_W, ND_X, ND_Y, ND_Z)
from pdcmap.mapping.pyramid import (FULLY_VALID, HAS_FREE_ONLY, HAS_SENSOR, NO_DATA, build_pyramid_packed,
                                    query_rect_nb)
from pdcmap.mapping.sensor_model import (SensorParams, fuse_o_nb, inverse_sensor_model_inv_nb, sensor_free_threshold,
                                         sensor_params, sigma_nb, tau_nb)

SKIP, FREE, SPLIT = 0, 1, 2
# SPLIT, refined: entirely in front of the surface, inside the image, but over a partly
# valid footprint (holes, speckle), so only the voxels over valid pixels get l_min.
FRONT = 3
# FREE over free-space-only pixels alone, with the free-only cap on: counted updates.
FREE_COUNTED = 4

# fastmath without the no-NaN / no-inf assumptions: the kernels use +-inf sentinels.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

# Margin of the bulk-free test: farthest corner < pooled min depth - FREE_MARGIN * sigma.
FREE_MARGIN = 1.25 * 3.0

_CHILD_OFFSETS = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], dtype=np.int32)


# ------------------------------------------------------------------ inputs

@njit(cache=True, nogil=True)
def _prepare(depth, sigma_in, has_sigma, free_in, has_free, sensor, out):
    model, k_sigma, s_min, s_max = sensor.sigma_model_id, sensor.k_sigma, sensor.sigma_min, sensor.sigma_max
    near, far = sensor.near_plane, sensor.far_plane
    h, w = depth.shape
    n_valid = 0
    for v in range(h):
        for u in range(w):
            z = depth[v, u]
            ok = z >= near and z <= far  # False for NaN
            if has_sigma:
                s = sigma_in[v, u]
                ok = ok and s > 0.0 and s < np.inf
            else:
                s = sigma_nb(z, model, k_sigma, s_min, s_max) if ok else 0.0
            if ok:
                inv3 = 1.0 / (3.0 * s)
                out[v, u, 0] = z
                out[v, u, 1] = -inv3 if (has_free and free_in[v, u]) else inv3
                n_valid += 1
            else:
                out[v, u, 0] = 0.0
                out[v, u, 1] = 0.0
    return n_valid


def prepare_frame(depth: np.ndarray, sigma: np.ndarray | None, free_only: np.ndarray | None,
                  sensor: SensorParams):
    """Validate and clean one frame's inputs into a packed image.

    Parameters
    ----------
    depth : (H, W) array
        Depth (m); 0, NaN, inf and values outside the sensor's [near, far] planes are
        invalid.
    sigma : (H, W) array or None
        Per-pixel uncertainty (m); None uses sigma(z) of ``sensor``. Pixels with a
        non-finite or non-positive sigma are invalid.
    free_only : (H, W) bool array or None
        Pixels integrated as free space only.
    sensor : SensorParams

    Returns
    -------
    image : (H, W, 2) float32
        Per pixel (depth, 1 / (3 sigma)): depth 0 where invalid; the second value
        negated where the pixel is free space only (one gather per voxel reads all).
    n_valid : int

    Raises
    ------
    ValueError
        On wrong shapes or negative depth.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise ValueError(f"depth must be a non-empty 2-D image, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be floating point metres, got dtype {depth.dtype}")
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        if (depth < 0).any():
            raise ValueError("depth has negative values (invalid pixels must be 0 or NaN)")
    h, w = depth.shape
    has_sigma = sigma is not None
    if has_sigma:
        sigma = np.asarray(sigma)
        if sigma.shape != depth.shape:
            raise ValueError(f"sigma has shape {sigma.shape}, depth {depth.shape}")
        sigma = np.ascontiguousarray(sigma, dtype=np.float32)
    else:
        sigma = depth
    has_free = free_only is not None
    if has_free:
        free_only = np.asarray(free_only)
        if free_only.shape != depth.shape:
            raise ValueError(f"free_only has shape {free_only.shape}, depth {depth.shape}")
        free_only = np.ascontiguousarray(free_only, dtype=bool)
    else:
        free_only = np.zeros((1, 1), bool)
    out = np.empty((h, w, 2), np.float32)
    n_valid = _prepare(depth, sigma, has_sigma, free_only, has_free, sensor, out)
    return out, int(n_valid)


# ------------------------------------------------------------------ traversal

@njit(cache=True, nogil=True, inline="always")
def _grow(bounds, px, py, pz, fx, fy, cx, cy):
    """Bounds (u_min, u_max, v_min, v_max) grown by the projection of a camera point."""
    iz = 1.0 / pz
    u = fx * px * iz + cx
    v = fy * py * iz + cy
    return min(bounds[0], u), max(bounds[1], u), min(bounds[2], v), max(bounds[3], v)


@njit(cache=True, nogil=True, inline="always")
def _pixel_index(u, limit):
    # Nearest pixel floor(u + 0.5), clamped into [-1, limit] so huge values stay ints.
    x = u + 0.5
    if x < -1.0:
        return -1
    if x > limit + 1.0:
        return limit
    return int(np.floor(x))


@njit(cache=True, nogil=True, inline="always")
def classify_box_nb(p0, p1, p2, ex0, ex1, ex2, ey0, ey1, ey2, ez0, ez1, ez2, fx, fy, cx, cy,
                    width, height, pcells, pinfo, near, k_tau, tau_min, tau_max, can_free, counted):
    """SKIP / FREE / SPLIT for a box with camera-frame corner p and edge vectors e (m).

    SKIP: no voxel centre inside can get an update (behind the camera, outside the
    image, no valid pixel in the footprint, or everything at least tau behind the
    surface). FREE: every voxel centre gets l_min (in front of the surface by more than
    3.75 sigma over a fully valid footprint inside the image). FRONT: as FREE but over a
    partly valid footprint (or FREE when ``can_free`` is off). SPLIT: anything else.
    With ``counted`` (the free-only cap on), FREE becomes FREE_COUNTED over free-only
    pixels alone and FRONT over free-only and sensor pixels together.
    """
    z_lo = p2 + min(ex2, 0.0) + min(ey2, 0.0) + min(ez2, 0.0)
    z_hi = p2 + max(ex2, 0.0) + max(ey2, 0.0) + max(ez2, 0.0)
    if z_hi <= near:
        return SKIP
    straddle = z_lo <= near
    bounds = (np.inf, -np.inf, np.inf, -np.inf)
    for c in range(8):
        a, b, e = (c >> 2) & 1, (c >> 1) & 1, c & 1
        qz = p2 + a * ex2 + b * ey2 + e * ez2
        if qz > near:
            bounds = _grow(bounds, p0 + a * ex0 + b * ey0 + e * ez0, p1 + a * ex1 + b * ey1 + e * ez1,
                           qz, fx, fy, cx, cy)
    if straddle:
        # Clip against the near plane: add the edges' intersections with it.
        for c in range(8):
            a, b, e = (c >> 2) & 1, (c >> 1) & 1, c & 1
            qx = p0 + a * ex0 + b * ey0 + e * ez0
            qy = p1 + a * ex1 + b * ey1 + e * ez1
            qz = p2 + a * ex2 + b * ey2 + e * ez2
            for axis in range(3):
                if (c >> (2 - axis)) & 1:
                    continue  # visit each edge once, from its lower corner
                if axis == 0:
                    rx, ry, rz = qx + ex0, qy + ex1, qz + ex2
                elif axis == 1:
                    rx, ry, rz = qx + ey0, qy + ey1, qz + ey2
                else:
                    rx, ry, rz = qx + ez0, qy + ez1, qz + ez2
                if (qz > near) != (rz > near):
                    f = (near - qz) / (rz - qz)
                    bounds = _grow(bounds, qx + f * (rx - qx), qy + f * (ry - qy), near, fx, fy, cx, cy)
    return _classify_footprint(pcells, pinfo, bounds[0], bounds[1], bounds[2], bounds[3], width, height,
                               straddle, z_lo, z_hi, near, k_tau, tau_min, tau_max, can_free, counted)


@njit(cache=True, nogil=True, inline="always")
def _classify_footprint(pcells, pinfo, u_lo, u_hi, v_lo, v_hi, width, height, straddle, z_lo, z_hi, near,
                        k_tau, tau_min, tau_max, can_free, counted):
    """Label a box by its image footprint [u_lo, u_hi] x [v_lo, v_hi] (pixel coordinates)."""
    u0 = _pixel_index(u_lo, width)
    u1 = _pixel_index(u_hi, width)
    v0 = _pixel_index(v_lo, height)
    v1 = _pixel_index(v_hi, height)
    if u1 < 0 or v1 < 0 or u0 > width - 1 or v0 > height - 1:
        return SKIP
    inside = u0 >= 0 and v0 >= 0 and u1 <= width - 1 and v1 <= height - 1
    u0 = max(u0, 0)
    v0 = max(v0, 0)
    u1 = min(u1, width - 1)
    v1 = min(v1, height - 1)
    st, zmn, zmx, smx, flags = query_rect_nb(pcells, pinfo, u0, u1, v0, v1)
    if st == NO_DATA:
        return SKIP
    # Every voxel is at least tau(z_r) behind its pixel's surface: no update.
    if max(z_lo, near) - zmx >= tau_nb(zmx, k_tau, tau_min, tau_max):
        return SKIP
    if z_hi < zmn - FREE_MARGIN * smx and inside and not straddle:
        if can_free and st == FULLY_VALID:
            if not counted or not flags & HAS_FREE_ONLY:
                return FREE
            if not flags & HAS_SENSOR:
                return FREE_COUNTED
        return FRONT
    return SPLIT


@njit(cache=True, nogil=True, inline="always")
def classify_aabb_nb(cx_, cy_, cz_, hx, hy, hz, fx, fy, cx, cy, width, height, pcells, pinfo, near,
                     k_tau, tau_min, tau_max, can_free, counted):
    """:func:`classify_box_nb` for a camera-frame axis-aligned box (centre, half sizes).

    Cheaper than projecting eight corners: the footprint of the box clipped to
    z >= near is bounded by the extreme ratios x / z and y / z over its x-z and y-z
    rectangles. Used on a rotated box's bounding box the answer stays conservative.
    """
    z_lo = cz_ - hz
    z_hi = cz_ + hz
    if z_hi <= near:
        return SKIP
    straddle = z_lo <= near
    iz0 = 1.0 / max(z_lo, near)
    iz1 = 1.0 / z_hi
    x0 = cx_ - hx
    x1 = cx_ + hx
    y0 = cy_ - hy
    y1 = cy_ + hy
    u_lo = fx * x0 * (iz0 if x0 < 0.0 else iz1) + cx
    u_hi = fx * x1 * (iz0 if x1 > 0.0 else iz1) + cx
    v_lo = fy * y0 * (iz0 if y0 < 0.0 else iz1) + cy
    v_hi = fy * y1 * (iz0 if y1 > 0.0 else iz1) + cy
    return _classify_footprint(pcells, pinfo, u_lo, u_hi, v_lo, v_hi, width, height, straddle, z_lo, z_hi,
                               near, k_tau, tau_min, tau_max, can_free, counted)


def _classify_octants(coords, level, camera, pyramid, origin, voxel_size, sensor, can_free, counted, codes):
    """Label octants at ``level`` SKIP / FREE / SPLIT (DESIGN §3.4 step 2).

    Parameters
    ----------
    coords : (n, 3) int32
        Octant coordinates in units of 2^level voxels.
    camera : Camera
    pyramid : DepthPyramid
        The frame's pooled depth.
    origin : (3,) float64 ; voxel_size : float
        The map's minimum corner (m, world) and finest voxel edge (m).
    sensor : SensorParams
    can_free : bool
        Whether octants of this level may be integrated as free in bulk.
    counted : bool
        The free-only cap is on (see :func:`classify_box_nb`).
    codes : (n,) int8
        Output labels SKIP / FREE / SPLIT / FRONT / FREE_COUNTED (see :func:`classify_box_nb`).
    """
    R, t = camera.R_CW, camera.t_CW
    fx, fy, cx, cy, width, height = camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height
    pcells, pinfo = pyramid
    near, k_tau, tau_min, tau_max = sensor.near_plane, sensor.k_tau, sensor.tau_min, sensor.tau_max
    size = voxel_size * (1 << level)
    ex0, ex1, ex2 = R[0, 0] * size, R[1, 0] * size, R[2, 0] * size
    ey0, ey1, ey2 = R[0, 1] * size, R[1, 1] * size, R[2, 1] * size
    ez0, ez1, ez2 = R[0, 2] * size, R[1, 2] * size, R[2, 2] * size
    for i in prange(coords.shape[0]):
        wx = origin[0] + coords[i, 0] * size
        wy = origin[1] + coords[i, 1] * size
        wz = origin[2] + coords[i, 2] * size
        p0 = R[0, 0] * wx + R[0, 1] * wy + R[0, 2] * wz + t[0]
        p1 = R[1, 0] * wx + R[1, 1] * wy + R[1, 2] * wz + t[1]
        p2 = R[2, 0] * wx + R[2, 1] * wy + R[2, 2] * wz + t[2]
        code = classify_box_nb(p0, p1, p2, ex0, ex1, ex2, ey0, ey1, ey2, ez0, ez1, ez2, fx, fy, cx, cy,
                               width, height, pcells, pinfo, near, k_tau, tau_min, tau_max, can_free, counted)
        codes[i] = code


# Small work lists run serially: on a shared machine a parallel region can cost a
# scheduler time slice (milliseconds) before the second thread runs.
_classify_serial = njit(cache=True, nogil=True, fastmath=FASTMATH)(_classify_octants)
_classify_parallel = njit(cache=True, nogil=True, fastmath=FASTMATH, parallel=True)(_classify_octants)
PARALLEL_MIN_OCTANTS = 4096


def classify_octants(coords, level, camera, pyramid, origin, voxel_size, sensor, can_free, codes, counted=False):
    """Label octants SKIP / FREE / SPLIT; see :func:`_classify_octants` for arguments."""
    fn = _classify_parallel if coords.shape[0] >= PARALLEL_MIN_OCTANTS else _classify_serial
    fn(coords, level, camera, pyramid, origin, voxel_size, sensor, can_free, counted, codes)


# ------------------------------------------------------------------ bulk free space

@njit(cache=True, nogil=True)
def _prune(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals, meta,
           ch_modes, ch_thr, ch_flips, nid, w_max, stack):
    """:func:`~pdcmap.mapping.octree.prune_node`, stamping the watched predicates' flips."""
    ot.watch_prune(ch_modes, ch_thr, ch_flips, meta, nd_i[nid, ND_LEVEL], nd_i[nid, ND_X], nd_i[nid, ND_Y],
                   nd_i[nid, ND_Z], nd_f[nid, ND_MAX])
    ot.prune_node(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals,
                  meta, nid, w_max, stack)


@njit(cache=True, nogil=True)
def _free_nodes(tree, levels, coords, counted, l_min, w_max, order, ends, bids, bcounted):
    """:func:`apply_free`, step 1: the FREE octants' nodes and everything below them.

    Updates every node value met on the way (an own region; for ``counted[i]`` octants
    only values below the free-only cap, counting the update) and lists, per octant, the
    subtree's nodes (``order`` up to ``ends[i]``, breadth first) and, for all octants,
    the blocks below (returned: their number, in ``bids``; ``bcounted``: their octant's
    ``counted``).
    """
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    tiles, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips = tree.changes
    cap = meta[M_FO_CAP]
    cnt = 0
    n_blocks = 0
    for i in range(levels.shape[0]):
        ot.mark_changed(tiles, meta, levels[i], coords[i, 0], coords[i, 1], coords[i, 2])
        nid = ot.find_or_make_node(nd_f, nd_u, nd_i, nd_free, dense, linfo, hkeys, hvals, meta,
                                   levels[i], coords[i, 0], coords[i, 1], coords[i, 2])
        head = cnt
        order[cnt] = nid
        cnt += 1
        while head < cnt:
            m = order[head]
            head += 1
            lv = nd_i[m, ND_LEVEL]
            if lv == BLOCK_LEVEL:
                bid = nd_i[m, ND_BLOCK]
                if bid >= 0:
                    bids[n_blocks] = bid
                    bcounted[n_blocks] = counted[i]
                    n_blocks += 1
                    continue
            mask = nd_u[m, ND_MASK]
            if mask != 255 and counted[i] and nd_u[m, ND_FO] >= cap:
                pass  # the own region has taken all the free-only evidence it may
            elif mask != 255:
                if counted[i]:
                    nd_u[m, ND_FO] += 1
                o0, w0 = nd_f[m, ND_O], nd_u[m, ND_W]
                o, w = fuse_o_nb(o0, w0, l_min, w_max)
                nd_f[m, ND_O] = o
                nd_u[m, ND_W] = w
                if ch_modes.shape[0]:
                    ot.watch_node_value(ch_modes, ch_thr, ch_flips, meta, lv, nd_i[m, ND_X], nd_i[m, ND_Y],
                                        nd_i[m, ND_Z], mask, o0, w0, o, w)
            if mask != 0:
                x, y, z = nd_i[m, ND_X], nd_i[m, ND_Y], nd_i[m, ND_Z]
                for c in range(8):
                    if mask & (1 << c):
                        cx_, cy_, cz_ = ot.child_coords(x, y, z, c)
                        order[cnt] = ot.find_node(dense, linfo, hkeys, hvals, meta, lv - 1, cx_, cy_, cz_)
                        cnt += 1
        ends[i] = cnt
    return n_blocks


def _free_blocks(tree, bids, bcounted, l_min, w_max):
    """:func:`apply_free`, step 2: l_min into every cell of blocks ``bids`` (of blocks
    ``bcounted``, counted, into cells below the free-only cap), their summaries."""
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    bk_c = tree.block_counts
    tiles, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips = tree.changes
    meta = tree.meta
    cap = meta[M_FO_CAP]
    for i in prange(bids.shape[0]):
        bid = bids[i]
        n = 8 >> bk_i[bid, BK_SCALE]
        if bcounted[i]:
            _free_cells(bk_o, bk_w, bk_c, bid, n, 0, 0, 0, n, l_min, w_max, cap)
            ot.block_summary(bk_o, bk_w, bk_f, bk_i, bid)
            ot.watch_block(bk_o, bk_w, bk_i, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips, meta, bid, True)
            continue
        for c in range(n * n * n):
            # fuse_o_nb written as selects (no branches in the loop): the same values.
            o = np.float64(bk_o[bid, c])
            w = bk_w[bid, c]
            capped = o * (w_max - 1) / w_max + l_min
            bk_o[bid, c] = l_min if w == 0 else (o + l_min if w < w_max else capped)
            bk_w[bid, c] = min(w + 1, w_max)
        ot.block_summary(bk_o, bk_w, bk_f, bk_i, bid)
        # Flip stamps of blocks in one tile are the same value: concurrent writes agree.
        ot.watch_block(bk_o, bk_w, bk_i, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips, meta, bid, True)


_free_blocks_serial = njit(cache=True, nogil=True)(_free_blocks)
_free_blocks_parallel = njit(cache=True, nogil=True, parallel=True)(_free_blocks)
# Shorter lists run serially: on a shared machine a parallel region can cost a
# scheduler time slice; these lists are worth at least about a millisecond of work.
PARALLEL_MIN_FREE_BLOCKS = 1024
PARALLEL_MIN_LOOKUPS = 8192


@njit(cache=True, nogil=True)
def _free_summaries(tree, order, ends, saturated, w_max, stack):
    """:func:`apply_free`, step 3: summaries bottom-up per octant, pruning saturated ones."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    bk_c = tree.block_counts
    tiles, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips = tree.changes
    begin = 0
    for i in range(ends.shape[0]):
        for j in range(ends[i] - 1, begin - 1, -1):
            m = order[j]
            if ot.summarise(nd_f, nd_u, nd_i, bk_f, bk_i, dense, linfo, hkeys, hvals, meta, m, saturated):
                _prune(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals,
                       meta, ch_modes, ch_thr, ch_flips, m, w_max, stack)
        begin = ends[i]


def apply_free(tree, levels, coords, l_min, w_max, saturated, order, stack, counted=None):
    """Integrate octants as free in bulk: their value and everything already below.

    Three steps: node values and the list of blocks below (serial, it may create
    nodes), the blocks' cells (parallel over blocks for long lists), then summaries
    and pruning bottom-up, octant by octant (serial). The octants are disjoint, so
    this equals integrating them one after the other; only the ids of nodes created
    here may differ, which no result depends on (exports are in canonical order).

    Parameters
    ----------
    tree : OctreeArrays
    levels : (n,) int64 ; coords : (n, 3) int32
        The FREE octants.
    order, stack : int32 scratch of node capacity.
    counted : (n,) bool, optional
        Octants over free-space-only pixels alone (FREE_COUNTED): counted updates.
    """
    if counted is None:
        counted = np.zeros(levels.shape[0], np.bool_)
    ends = np.empty(levels.shape[0], np.int64)
    bids = np.empty(tree.blocks.o.shape[0], np.int64)
    bcounted = np.empty(tree.blocks.o.shape[0], np.bool_)
    n_blocks = _free_nodes(tree, levels, coords, counted, l_min, w_max, order, ends, bids, bcounted)
    bids = bids[:n_blocks]
    bcounted = bcounted[:n_blocks]
    fn = _free_blocks_parallel if n_blocks >= PARALLEL_MIN_FREE_BLOCKS else _free_blocks_serial
    fn(tree, bids, bcounted, l_min, w_max)
    _free_summaries(tree, order, ends, saturated, w_max, stack)


# ------------------------------------------------------------------ blocks

@njit(cache=True, nogil=True, inline="always")
def scale_for_depth(z, z_thresholds, max_scale):
    """Block scale for a block centre at depth z: thresholds on z, capped."""
    s = 0
    while s < max_scale and z >= z_thresholds[s]:
        s += 1
    return s


@njit(cache=True, nogil=True, inline="always")
def _block_centre_depth(bx, by, bz, R, t, origin, voxel_size):
    h = 4.0 * voxel_size
    wx = origin[0] + bx * 8.0 * voxel_size + h
    wy = origin[1] + by * 8.0 * voxel_size + h
    wz = origin[2] + bz * 8.0 * voxel_size + h
    return R[2, 0] * wx + R[2, 1] * wy + R[2, 2] * wz + t[2]


def _find_blocks(tree, coords, bids, nids, is_new):
    """The existing blocks at ``coords``; returns how many are missing."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    missing = 0
    for i in prange(coords.shape[0]):
        nid = ot.find_node(dense, linfo, hkeys, hvals, meta, BLOCK_LEVEL, coords[i, 0], coords[i, 1], coords[i, 2])
        bid = nd_i[nid, ND_BLOCK] if nid >= 0 else -1
        bids[i] = bid
        nids[i] = nid
        is_new[i] = bid < 0
        missing += bid < 0
    return missing


_find_blocks_serial = njit(cache=True, nogil=True)(_find_blocks)
_find_blocks_parallel = njit(cache=True, nogil=True, parallel=True)(_find_blocks)


@njit(cache=True, nogil=True)
def _make_blocks(tree, coords, camera, origin, voxel_size, z_thresholds, max_scale, bids, nids, is_new):
    """Create the blocks :func:`_find_blocks` did not find; new ones get s(z) directly."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    tiles, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips = tree.changes
    R, t = camera.R_CW, camera.t_CW
    for i in range(coords.shape[0]):
        if not is_new[i]:
            continue
        bx, by, bz = coords[i, 0], coords[i, 1], coords[i, 2]
        z = _block_centre_depth(bx, by, bz, R, t, origin, voxel_size)
        s = scale_for_depth(z, z_thresholds, max_scale)
        bid, new = ot.find_or_make_block(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free,
                                         tree.block_counts, dense, linfo, hkeys, hvals, meta, bx, by, bz, s)
        if new:  # masks of the inherited value (its slot may hold an old block's)
            ot.watch_block(bk_o, bk_w, bk_i, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips, meta, bid, False)
        bids[i] = bid
        nids[i] = bk_i[bid, BK_NODE]


def allocate_blocks(tree, coords, camera, origin, voxel_size, z_thresholds, max_scale, bids, nids, is_new):
    """Find or create the blocks at ``coords`` (block units); new ones get s(z) directly.

    The look-up of existing blocks (most of them) runs in parallel for long lists; the
    creation of the others is serial, in list order.
    """
    fn = _find_blocks_parallel if coords.shape[0] >= PARALLEL_MIN_LOOKUPS else _find_blocks_serial
    if fn(tree, coords, bids, nids, is_new):
        _make_blocks(tree, coords, camera, origin, voxel_size, z_thresholds, max_scale, bids, nids, is_new)


@njit(cache=True, nogil=True, inline="always")
def _coarsen(bk_o, bk_w, bk_c, b, s, counted):
    """Scale s -> s + 1 in place: mean o and rounded mean w of observed children (with
    ``counted``, the largest free-only count of all eight)."""
    n = 8 >> s
    m = n >> 1
    for a in range(m):
        for bb in range(m):
            for c in range(m):
                so = 0.0
                sw = 0.0
                k = 0
                for da in range(2):
                    for db in range(2):
                        for dc in range(2):
                            q = ((2 * a + da) * n + 2 * bb + db) * n + 2 * c + dc
                            wq = bk_w[b, q]
                            if wq > 0:
                                so += bk_o[b, q]
                                sw += wq
                                k += 1
                p = (a * m + bb) * m + c
                if counted:
                    mc = np.uint8(0)
                    for da in range(2):
                        for db in range(2):
                            for dc in range(2):
                                q = ((2 * a + da) * n + 2 * bb + db) * n + 2 * c + dc
                                mc = max(mc, ot.cell_count(bk_c, b, q))
                    ot.set_cell_count(bk_c, b, p, mc)
                if k > 0:
                    bk_o[b, p] = so / k
                    bk_w[b, p] = max(1, int(np.floor(sw / k + 0.5)))
                else:
                    bk_o[b, p] = 0.0
                    bk_w[b, p] = 0


@njit(cache=True, nogil=True, inline="always")
def _refine(bk_o, bk_w, bk_c, b, s, counted):
    """Scale s -> s - 1 in place: every child copies its parent (descending order),
    with ``counted`` its free-only count too."""
    n = 8 >> s
    f = n << 1
    for q in range(f * f * f - 1, -1, -1):
        i = q // (f * f)
        j = (q // f) % f
        k = q % f
        p = ((i >> 1) * n + (j >> 1)) * n + (k >> 1)
        bk_o[b, q] = bk_o[b, p]
        bk_w[b, q] = bk_w[b, p]
        if counted:
            ot.set_cell_count(bk_c, b, q, ot.cell_count(bk_c, b, p))


@njit(cache=True, nogil=True, inline="always")
def _integrate_cells(bk_o, bk_w, bk_c, b, n, i0, i1, j0, j1, k0, k1, p0x, p0y, p0z, cell, R, fx, fy, cx, cy,
                     image, near, k_tau, tau_min, tau_max, l_min, l_max, w_max, cap):
    """Per-cell inverse sensor model updates of cells [i0, i1) x [j0, j1) x [k0, k1).

    (p0x, p0y, p0z) is the camera-frame centre of cell (0, 0, 0) of the block. With the
    free-only cap ``cap`` > 0, free-only updates are counted and bounded, and occupied
    sensor updates override (see the module docstring).
    """
    height, width = image.shape[0], image.shape[1]
    cnt = 0
    for i in range(i0, i1):
        for j in range(j0, j1):
            qx = p0x + i * cell * R[0, 0] + j * cell * R[0, 1]
            qy = p0y + i * cell * R[1, 0] + j * cell * R[1, 1]
            qz = p0z + i * cell * R[2, 0] + j * cell * R[2, 1]
            base = (i * n + j) * n
            for k in range(k0, k1):
                z = qz + k * cell * R[2, 2]
                if z <= near:
                    continue
                x = qx + k * cell * R[0, 2]
                y = qy + k * cell * R[1, 2]
                iz = 1.0 / z
                uf = fx * x * iz + cx + 0.5
                vf = fy * y * iz + cy + 0.5
                if uf < 0.0 or vf < 0.0 or uf >= width or vf >= height:
                    continue
                ui = int(uf)
                vi = int(vf)
                zr = image[vi, ui, 0]
                if zr <= 0.0:
                    continue
                dz = z - zr
                if dz >= tau_max:  # d >= dz: beyond any tau
                    continue
                inv3 = image[vi, ui, 1]  # 1 / (3 sigma), negative for free-space-only pixels
                free_only = inv3 < 0.0
                inv3 = abs(inv3)
                if dz * inv3 < -1.0:  # d <= dz < -3 sigma: the free plateau, no range needed
                    l = l_min
                else:
                    tau_ = tau_nb(zr, k_tau, tau_min, tau_max)
                    d = dz * np.sqrt(x * x + y * y + z * z) * iz
                    if d >= tau_:
                        continue
                    l = inverse_sensor_model_inv_nb(d, inv3, tau_, l_min, l_max)
                    if free_only and l >= 0.0:
                        continue
                c = base + k
                if cap > 0:
                    n_c = ot.cell_count(bk_c, b, c)
                    if free_only:
                        if n_c >= cap:  # FO_CLOSED included
                            continue
                        ot.set_cell_count(bk_c, b, c, n_c + 1)
                    elif l > 0.0:
                        if n_c > 0 and n_c != FO_CLOSED:  # the sensor overrides free-only evidence
                            bk_o[b, c] = 0.0
                            bk_w[b, c] = 0
                        ot.set_cell_count(bk_c, b, c, FO_CLOSED)
                o, w = fuse_o_nb(bk_o[b, c], bk_w[b, c], l, w_max)
                bk_o[b, c] = o
                bk_w[b, c] = w
                cnt += 1
    return cnt


@njit(cache=True, nogil=True, inline="always")
def _free_cells(bk_o, bk_w, bk_c, b, n, i0, j0, k0, m, l_min, w_max, cap):
    """l_min into the m^3 cells from (i0, j0, k0); with ``cap`` > 0 as counted free-only
    updates, into cells below the cap only. Returns the number of cells updated."""
    if cap == 0:
        for i in range(i0, i0 + m):
            for j in range(j0, j0 + m):
                base = (i * n + j) * n
                for k in range(k0, k0 + m):
                    o, w = fuse_o_nb(bk_o[b, base + k], bk_w[b, base + k], l_min, w_max)
                    bk_o[b, base + k] = o
                    bk_w[b, base + k] = w
        return m * m * m
    cnt = 0
    for i in range(i0, i0 + m):
        for j in range(j0, j0 + m):
            base = (i * n + j) * n
            for k in range(k0, k0 + m):
                n_c = ot.cell_count(bk_c, b, base + k)
                if n_c >= cap:
                    continue
                ot.set_cell_count(bk_c, b, base + k, n_c + 1)
                o, w = fuse_o_nb(bk_o[b, base + k], bk_w[b, base + k], l_min, w_max)
                bk_o[b, base + k] = o
                bk_w[b, base + k] = w
                cnt += 1
    return cnt


@njit(cache=True, nogil=True, inline="always")
def _free_pairs(bk_o, bk_w, bk_c, b, n, i0, j0, k0, m, p0x, p0y, p0z, cell, R, fx, fy, cx, cy, image,
                l_min, w_max, cap):
    """l_min into 2 x 2 x 2-cell groups of a FRONT sub-cube whose centre pixel is valid.

    Coarse free-space integration (as a block at the next scale would): one projection
    per group instead of eight. FRONT guarantees that every valid pixel of the
    footprint lies more than 3.75 sigma behind the sub-cube, so a group is only ever
    given free space, over a measured pixel next to its cells' own ones. With the
    free-only cap ``cap`` > 0, a group whose centre pixel is free space only takes
    counted updates.
    """
    cnt = 0
    for gi in range(i0, i0 + m, 2):
        for gj in range(j0, j0 + m, 2):
            for gk in range(k0, k0 + m, 2):
                fa, fb, fc = (gi + 0.5) * cell, (gj + 0.5) * cell, (gk + 0.5) * cell
                x = p0x + fa * R[0, 0] + fb * R[0, 1] + fc * R[0, 2]
                y = p0y + fa * R[1, 0] + fb * R[1, 1] + fc * R[1, 2]
                z = p0z + fa * R[2, 0] + fb * R[2, 1] + fc * R[2, 2]
                iz = 1.0 / z
                ui = int(fx * x * iz + cx + 0.5)
                vi = int(fy * y * iz + cy + 0.5)
                if image[vi, ui, 0] <= 0.0:
                    continue
                group_cap = cap if image[vi, ui, 1] < 0.0 else 0
                cnt += _free_cells(bk_o, bk_w, bk_c, b, n, gi, gj, gk, 2, l_min, w_max, group_cap)
    return cnt


@njit(parallel=True, cache=True, nogil=True, fastmath=FASTMATH)
def integrate_blocks(tree, bids, is_new, front, camera, image, pyramid, origin, voxel_size, sensor,
                     z_thresholds, hysteresis, max_scale, coarse_free, n_updates):
    """Voxel-by-voxel integration of blocks (DESIGN §3.2-3.4), parallel over blocks.

    Existing blocks first move at most one scale step towards s(z) of their centre's
    depth, with ``hysteresis`` metres of margin. Each half-block sub-cube is then
    classified like an octant: skipped, integrated as free in one go (every cell gets
    l_min, exactly what the per-cell model gives there), or updated cell by cell from
    each cell centre's nearest pixel. With ``coarse_free``, blocks (``front[i]``) and
    sub-cubes in front of the surface over a partly valid footprint are integrated in
    2^3-cell groups (:func:`_free_pairs`).

    Parameters
    ----------
    tree : OctreeArrays
    bids : (m,) int64
        The blocks; ``is_new[i]``: block ``bids[i]`` was created this frame (it already
        has its scale), ``front[i]``: it lies wholly in front of the surface.
    camera : Camera
    image : (H, W, 2) float32
        The frame from :func:`prepare_frame`; ``pyramid`` its :class:`DepthPyramid`.
    origin : (3,) float64 ; voxel_size : float
        The map's minimum corner (m, world) and finest voxel edge (m).
    sensor : SensorParams
    z_thresholds : (3,) float64 ; hysteresis : float ; max_scale : int
        Block scale thresholds on depth (m), their margin (m) and the coarsest scale.
    coarse_free : bool
        Coarse free-space integration on.
    n_updates : (m,) int32
        Output: number of cells updated in block ``bids[i]``.
    """
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    bk_c = tree.block_counts
    tiles, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips = tree.changes
    meta = tree.meta
    cap = meta[M_FO_CAP]
    counted = cap > 0
    R, t = camera.R_CW, camera.t_CW
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    pcells, pinfo = pyramid
    near, k_tau, tau_min, tau_max = sensor.near_plane, sensor.k_tau, sensor.tau_min, sensor.tau_max
    l_min, l_max, w_max = sensor.log_odds_min, sensor.log_odds_max, sensor.weight_max
    height, width = image.shape[0], image.shape[1]
    # Camera-frame half sizes of a box per unit of world edge (its bounding box).
    ax = 0.5 * (abs(R[0, 0]) + abs(R[0, 1]) + abs(R[0, 2]))
    ay = 0.5 * (abs(R[1, 0]) + abs(R[1, 1]) + abs(R[1, 2]))
    az = 0.5 * (abs(R[2, 0]) + abs(R[2, 1]) + abs(R[2, 2]))
    for ii in prange(bids.shape[0]):
        b = bids[ii]
        bx, by, bz = bk_i[b, BK_X], bk_i[b, BK_Y], bk_i[b, BK_Z]
        s = bk_i[b, BK_SCALE]
        rescaled = False
        if not is_new[ii]:
            zc = _block_centre_depth(bx, by, bz, R, t, origin, voxel_size)
            up = scale_for_depth(zc - hysteresis, z_thresholds, max_scale)
            down = scale_for_depth(zc + hysteresis, z_thresholds, max_scale)
            if up > s:
                _coarsen(bk_o, bk_w, bk_c, b, s, counted)
                s += 1
                rescaled = True
            elif down < s:
                _refine(bk_o, bk_w, bk_c, b, s, counted)
                s -= 1
                rescaled = True
            bk_i[b, BK_SCALE] = s
        n = 8 >> s
        cell = voxel_size * (1 << s)
        # Camera coordinates of the block's minimum corner and of its first cell centre.
        wx = origin[0] + bx * 8.0 * voxel_size
        wy = origin[1] + by * 8.0 * voxel_size
        wz = origin[2] + bz * 8.0 * voxel_size
        c0x = R[0, 0] * wx + R[0, 1] * wy + R[0, 2] * wz + t[0]
        c0y = R[1, 0] * wx + R[1, 1] * wy + R[1, 2] * wz + t[1]
        c0z = R[2, 0] * wx + R[2, 1] * wy + R[2, 2] * wz + t[2]
        h = 0.5 * cell
        p0x = c0x + h * (R[0, 0] + R[0, 1] + R[0, 2])
        p0y = c0y + h * (R[1, 0] + R[1, 1] + R[1, 2])
        p0z = c0z + h * (R[2, 0] + R[2, 1] + R[2, 2])
        cnt = 0
        if coarse_free and front[ii] and n >= 2:
            cnt = _free_pairs(bk_o, bk_w, bk_c, b, n, 0, 0, 0, n, p0x, p0y, p0z, cell, R, fx, fy, cx, cy, image,
                              l_min, w_max, cap)
        elif n < 4:
            if counted:
                cnt = _integrate_cells(bk_o, bk_w, bk_c, b, n, 0, n, 0, n, 0, n, p0x, p0y, p0z, cell, R, fx, fy, cx,
                                       cy, image, near, k_tau, tau_min, tau_max, l_min, l_max, w_max, cap)
            else:  # a literal 0: the inlined copy has no count branches
                cnt = _integrate_cells(bk_o, bk_w, bk_c, b, n, 0, n, 0, n, 0, n, p0x, p0y, p0z, cell, R, fx, fy, cx,
                                       cy, image, near, k_tau, tau_min, tau_max, l_min, l_max, w_max, 0)
        else:
            m = n >> 1
            e = m * cell
            for sc in range(8):
                a, bb, c = (sc >> 2) & 1, (sc >> 1) & 1, sc & 1
                # Centre of the sub-cube = corner + (a + 1/2, b + 1/2, c + 1/2) e along world axes.
                fa, fb, fc = (a + 0.5) * e, (bb + 0.5) * e, (c + 0.5) * e
                qx = c0x + fa * R[0, 0] + fb * R[0, 1] + fc * R[0, 2]
                qy = c0y + fa * R[1, 0] + fb * R[1, 1] + fc * R[1, 2]
                qz = c0z + fa * R[2, 0] + fb * R[2, 1] + fc * R[2, 2]
                code = classify_aabb_nb(qx, qy, qz, ax * e, ay * e, az * e, fx, fy, cx, cy, width, height,
                                        pcells, pinfo, near, k_tau, tau_min, tau_max, True, counted)
                if code == SKIP:
                    continue
                if code == FREE or code == FREE_COUNTED:
                    cnt += _free_cells(bk_o, bk_w, bk_c, b, n, a * m, bb * m, c * m, m, l_min, w_max,
                                       cap if code == FREE_COUNTED else 0)
                elif code == FRONT and coarse_free:
                    cnt += _free_pairs(bk_o, bk_w, bk_c, b, n, a * m, bb * m, c * m, m, p0x, p0y, p0z, cell, R,
                                       fx, fy, cx, cy, image, l_min, w_max, cap)
                elif counted:
                    cnt += _integrate_cells(bk_o, bk_w, bk_c, b, n, a * m, a * m + m, bb * m, bb * m + m,
                                            c * m, c * m + m, p0x, p0y, p0z, cell, R, fx, fy, cx, cy,
                                            image, near, k_tau, tau_min, tau_max, l_min, l_max, w_max, cap)
                else:  # a literal 0: the inlined copy has no count branches
                    cnt += _integrate_cells(bk_o, bk_w, bk_c, b, n, a * m, a * m + m, bb * m, bb * m + m,
                                            c * m, c * m + m, p0x, p0y, p0z, cell, R, fx, fy, cx, cy,
                                            image, near, k_tau, tau_min, tau_max, l_min, l_max, w_max, 0)
        n_updates[ii] = cnt
        if cnt or rescaled:
            ot.mark_changed(tiles, meta, BLOCK_LEVEL, bx, by, bz)
            ot.watch_block(bk_o, bk_w, bk_i, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips, meta, b, True)
        elif not is_new[ii]:
            continue  # cells unchanged: its summary, and its node's copy, stand
        ot.block_summary(bk_o, bk_w, bk_f, bk_i, b)
        nid = bk_i[b, BK_NODE]  # the level-3 node's summary is its block's
        nd_f[nid, ND_MAX] = bk_f[b, BK_MAX]
        nd_f[nid, ND_MIN] = bk_f[b, BK_MIN]
        nd_u[nid, ND_UNOBS] = bk_i[b, BK_UNOBS]


@njit(cache=True, nogil=True)
def finish_frame(tree, bids, nids, is_new, n_updates, split_levels, split_coords, saturated, w_max, stack,
                 bound_saturated=-np.inf, bound_sensor=-np.inf):
    """Release untouched new blocks; refresh summaries bottom-up along the traversal.

    The blocks' level-3 nodes already hold their block's summary
    (:func:`integrate_blocks` writes it); here they are only checked for pruning.

    With the free-only cap on, a block is also pruned when it is *saturated at the
    bound*: fully observed, every cell at the cap (it takes no more completion evidence)
    and its maximum o at or below ``bound_saturated`` (about cap x l_min: as free as the
    completion alone may make it). Free space carved by the completion alone never
    reaches ``saturated``, so without this its blocks would all stay. Such a block is
    kept, though, while some of its cells hold free evidence from sensor pixels (o below
    ``bound_sensor``, :func:`~pdcmap.mapping.sensor_model.sensor_free_threshold` at the
    cap) and others do not: the pruned value, their maximum, would erase what the sensor
    has seen (:meth:`~pdcmap.mapping.OccupancyMap.segments_sensor_free` reads it).
    """
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    bk_c = tree.block_counts
    tiles, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips = tree.changes
    for i in range(bids.shape[0]):
        nid = nids[i]
        if is_new[i] and n_updates[i] == 0:
            ot.release_block(bk_i, bk_free, nd_i, meta, bids[i])  # the node's value stands for it
        elif nd_u[nid, ND_UNOBS] == 0 and nd_f[nid, ND_MAX] <= saturated:
            _prune(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals,
                   meta, ch_modes, ch_thr, ch_flips, nid, w_max, stack)
        elif (nd_u[nid, ND_UNOBS] == 0 and nd_f[nid, ND_MAX] <= bound_saturated
              and (nd_f[nid, ND_MIN] >= bound_sensor or nd_f[nid, ND_MAX] < bound_sensor)
              and ot.block_count_range(bk_c, bk_i, bids[i])[0] >= meta[M_FO_CAP]):
            # Pruning raises cells to the block's max o: a change of value.
            ot.mark_changed(tiles, meta, BLOCK_LEVEL, nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z])
            _prune(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals,
                   meta, ch_modes, ch_thr, ch_flips, nid, w_max, stack)
    for i in range(split_levels.shape[0]):
        nid = ot.find_node(dense, linfo, hkeys, hvals, meta, split_levels[i], split_coords[i, 0],
                           split_coords[i, 1], split_coords[i, 2])
        if nid >= 0 and ot.summarise(nd_f, nd_u, nd_i, bk_f, bk_i, dense, linfo, hkeys, hvals, meta, nid,
                                     saturated):
            # Pruning raises cells to the region's max o: a change of value.
            ot.mark_changed(tiles, meta, split_levels[i], split_coords[i, 0], split_coords[i, 1], split_coords[i, 2])
            _prune(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals,
                   meta, ch_modes, ch_thr, ch_flips, nid, w_max, stack)


# ------------------------------------------------------------------ driver

def children_of(coords: np.ndarray) -> np.ndarray:
    """(8n, 3) int32 child octant coordinates of (n, 3) octants."""
    return (coords[:, None, :] * 2 + _CHILD_OFFSETS[None, :, :]).reshape(-1, 3)


@njit(cache=True, nogil=True)
def _sort_octants(coords, codes, with_children):
    """Octants by label: FREE ones (FREE or FREE_COUNTED, in order), which of those are
    FREE_COUNTED, split ones (SPLIT or FRONT, in order), which of those are FRONT, and
    the split ones' children (as :func:`children_of`, if asked)."""
    n = codes.shape[0]
    n_free = 0
    n_split = 0
    for i in range(n):
        n_free += codes[i] == FREE or codes[i] == FREE_COUNTED
        n_split += codes[i] == SPLIT or codes[i] == FRONT
    free = np.empty((n_free, 3), np.int32)
    free_counted = np.empty(n_free, np.bool_)
    split = np.empty((n_split, 3), np.int32)
    front = np.empty(n_split, np.bool_)
    children = np.empty((8 * n_split if with_children else 0, 3), np.int32)
    a = 0
    b = 0
    for i in range(n):
        code = codes[i]
        if code == FREE or code == FREE_COUNTED:
            free[a, 0], free[a, 1], free[a, 2] = coords[i, 0], coords[i, 1], coords[i, 2]
            free_counted[a] = code == FREE_COUNTED
            a += 1
        elif code == SPLIT or code == FRONT:
            x, y, z = coords[i, 0], coords[i, 1], coords[i, 2]
            split[b, 0], split[b, 1], split[b, 2] = x, y, z
            front[b] = code == FRONT
            if with_children:
                for c in range(8):
                    children[8 * b + c, 0] = 2 * x + ((c >> 2) & 1)
                    children[8 * b + c, 1] = 2 * y + ((c >> 1) & 1)
                    children[8 * b + c, 2] = 2 * z + (c & 1)
            b += 1
    return free, free_counted, split, front, children


def traverse(tree: ot.Octree, config, camera: Camera, sensor: SensorParams, pyr):
    """Top-down classification of the map's octants for one frame.

    Parameters
    ----------
    tree : Octree
    config : MapConfig
    camera : Camera
    sensor : SensorParams
    pyr : DepthPyramid

    Returns
    -------
    free_levels : (n,) int64 ; free_coords : (n, 3) int32
    free_counted : (n,) bool (those octants lie over free-space-only pixels alone)
    voxel_coords : (m, 3) int32 (blocks to integrate voxel by voxel)
    voxel_front : (m,) bool (those blocks lie wholly in front of the surface)
    split_levels : (p,) int64 ; split_coords : (p, 3) int32 (ascending level)
    """
    origin = config.origin_m
    bulk_min = config.bulk_free_min_level
    work = np.zeros((1, 3), np.int32)
    counted = tree.free_only_cap > 0
    free_l, free_c, free_k, split_l, split_c = [], [], [], [], []
    voxel = np.zeros((0, 3), np.int32)
    front = np.zeros(0, np.bool_)
    for level in range(tree.levels, BLOCK_LEVEL - 1, -1):
        if work.shape[0] == 0:
            break
        codes = np.empty(work.shape[0], np.int8)
        classify_octants(work, level, camera, pyr, origin, config.voxel_size, sensor, level >= bulk_min, codes,
                         counted)
        f, fk, s, front, children = _sort_octants(work, codes, level > BLOCK_LEVEL)
        if f.shape[0]:
            free_l.append(np.full(f.shape[0], level, np.int64))
            free_c.append(f)
            free_k.append(fk)
        if level > BLOCK_LEVEL:
            split_l.append(np.full(s.shape[0], level, np.int64))
            split_c.append(s)
            work = children
        else:
            voxel = s

    def cat(parts, shape, dtype):
        return np.concatenate(parts) if parts else np.zeros(shape, dtype)

    return (cat(free_l, (0,), np.int64), cat(free_c, (0, 3), np.int32), cat(free_k, (0,), np.bool_),
            np.ascontiguousarray(voxel), front, cat(split_l[::-1], (0,), np.int64),
            cat(split_c[::-1], (0, 3), np.int32))


class _Stopwatch:
    """Accumulates wall and CPU seconds per stage into a dict (diagnostics only)."""

    def __init__(self, sink: dict | None):
        self.sink = sink
        self._t = (time.perf_counter(), time.process_time())

    def lap(self, name: str) -> None:
        if self.sink is None:
            return
        now = (time.perf_counter(), time.process_time())
        wall, cpu = self.sink.get(name, (0.0, 0.0))
        self.sink[name] = (wall + now[0] - self._t[0], cpu + now[1] - self._t[1])
        self._t = now


def integrate_frame(tree: ot.Octree, config, depth, T_WC, intrinsics, sigma=None, free_only=None,
                    timings: dict | None = None) -> dict:
    """Integrate one frame into ``tree`` (see :meth:`OccupancyMap.integrate`).

    Parameters
    ----------
    timings : dict, optional
        If given, (wall s, CPU s) per stage are added to it.

    Returns
    -------
    dict
        Counts for diagnostics: valid pixels, FREE octants, voxel blocks, ...
    """
    clock = _Stopwatch(timings)
    tree.begin_change()
    sensor = sensor_params(config.sensor, config.near_plane, config.far_plane)
    R_CW, t_CW = pose_world_to_camera(T_WC)
    intr = intrinsics_tuple(intrinsics)
    image, n_valid = prepare_frame(depth, sigma, free_only, sensor)
    stats = {"valid_pixels": n_valid, "free_octants": 0, "voxel_blocks": 0, "new_blocks": 0, "voxel_updates": 0}
    if n_valid == 0:
        return stats
    height, width = image.shape[:2]
    camera = Camera.from_pose(R_CW, t_CW, intr, width, height)
    pyr = build_pyramid_packed(image)
    clock.lap("prepare")
    free_l, free_c, free_k, voxel_c, voxel_front, split_l, split_c = traverse(tree, config, camera, sensor, pyr)
    clock.lap("traverse")
    n_voxel = voxel_c.shape[0]
    tree.reserve(free_l.shape[0] + n_voxel + split_l.shape[0], n_voxel)
    arrays = tree.arrays()  # after reserve, which may replace the pools
    scratch_a = np.empty(tree.nd_f.shape[0], np.int32)
    scratch_b = np.empty(tree.nd_f.shape[0], np.int32)
    w_max = sensor.weight_max
    sat = float(config.saturated_free_log_odds)
    origin = config.origin_m
    if free_l.shape[0]:
        apply_free(arrays, free_l, free_c, sensor.log_odds_min, w_max, sat, scratch_a, scratch_b, free_k)
    clock.lap("bulk_free")
    bids = np.empty(n_voxel, np.int64)
    nids = np.empty(n_voxel, np.int64)
    is_new = np.empty(n_voxel, np.bool_)
    z_thr = np.asarray(config.scale_ratios, np.float64) * camera.fx * config.voxel_size
    allocate_blocks(arrays, voxel_c, camera, origin, config.voxel_size, z_thr, int(config.max_scale),
                    bids, nids, is_new)
    clock.lap("allocate")
    n_upd = np.zeros(n_voxel, np.int32)
    if n_voxel:
        # Dynamic chunks: blocks differ a lot in cost (surface, holes, free space).
        with numba.parallel_chunksize(32):
            integrate_blocks(arrays, bids, is_new, voxel_front, camera, image, pyr, origin, config.voxel_size,
                             sensor, z_thr, float(config.scale_hysteresis), int(config.max_scale),
                             config.free_space_integration_level > 0, n_upd)
    clock.lap("voxels")
    cap = tree.free_only_cap
    # 0.1 % short of cap x l_min: float32 sums of cap equal updates land on either side of it.
    bound_sat = 0.999 * cap * sensor.log_odds_min if cap > 0 else -np.inf
    bound_sensor = float(sensor_free_threshold(cap, sensor.log_odds_min)) if cap > 0 else -np.inf
    finish_frame(arrays, bids, nids, is_new, n_upd, split_l, split_c, sat, w_max, scratch_a, bound_sat,
                 bound_sensor)
    clock.lap("propagate")
    stats.update(free_octants=int(free_l.shape[0]), voxel_blocks=int(n_voxel),
                 new_blocks=int(is_new.sum()), voxel_updates=int(n_upd.sum()))
    return stats
