"""Queries on the octree (compiled): point values, volumes, leaves, dense grids, regions.

A point's occupancy is o = L w of the finest level holding data there (0 and
"unobserved" where nothing was ever integrated). Region queries use the nodes' and
blocks' max/min summaries to skip whole subtrees; unobserved space counts as o = 0 in
:func:`max_log_odds_in_box`, so the answer is conservative for planners.

All functions take the octree's arrays (an :class:`~pdcmap.mapping.octree.OctreeArrays`,
:meth:`Octree.arrays`), the map's origin (m, world coordinates of the cube's minimum
corner) and voxel size (m).
"""

from __future__ import annotations

import numpy as np

from pdcmap._numba import njit, prange
from pdcmap.mapping import octree as ot
from pdcmap.mapping.octree import (BK_MAX, BK_SCALE, BLOCK_LEVEL, FO_CLOSED, M_FO_CAP, M_K, M_N, M_NODES_HW,
                                   ND_BLOCK, ND_LEVEL, ND_MASK, ND_MAX, ND_O, ND_UNOBS, ND_W, ND_X, ND_Y, ND_Z)


@njit(parallel=True, cache=True, nogil=True)
def lookup_points(tree, points, origin, voxel_size, out_o, out_w):
    """(o, w) at each world point (N, 3); 0 / 0 outside the cube or where unobserved."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    n_side = meta[M_N]
    for i in prange(points.shape[0]):
        fx = (points[i, 0] - origin[0]) / voxel_size
        fy = (points[i, 1] - origin[1]) / voxel_size
        fz = (points[i, 2] - origin[2]) / voxel_size
        ok = fx >= 0 and fy >= 0 and fz >= 0 and fx < n_side and fy < n_side and fz < n_side
        if not ok:  # also catches NaN
            out_o[i] = 0.0
            out_w[i] = 0
            continue
        o, w = ot.voxel_value(nd_f, nd_u, nd_i, bk_o, bk_w, bk_i, dense, linfo, hkeys, hvals, meta,
                              int(fx), int(fy), int(fz))
        out_o[i] = o if w > 0 else 0.0
        out_w[i] = w


@njit(cache=True, nogil=True, inline="always")
def _popcount8(m):
    c = 0
    for b in range(8):
        c += (m >> b) & 1
    return c


@njit(cache=True, nogil=True)
def volume_voxels(tree, threshold, mode):
    """Observed volume, in finest voxels, with o < threshold (mode 0) or o > threshold (1).

    Coarse cells count at their true size.
    """
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    meta = tree.meta
    total = 0.0
    for nid in range(meta[M_NODES_HW]):
        lv = nd_i[nid, ND_LEVEL]
        if lv < 0:
            continue
        if lv == BLOCK_LEVEL and nd_i[nid, ND_BLOCK] >= 0:
            b = nd_i[nid, ND_BLOCK]
            s = bk_i[b, BK_SCALE]
            n = 8 >> s
            cell = float(1 << (3 * s))
            for c in range(n * n * n):
                if bk_w[b, c] > 0:
                    o = bk_o[b, c]
                    if (mode == 0 and o < threshold) or (mode == 1 and o > threshold):
                        total += cell
            continue
        if nd_u[nid, ND_W] == 0:
            continue
        o = nd_f[nid, ND_O]
        if not ((mode == 0 and o < threshold) or (mode == 1 and o > threshold)):
            continue
        if lv == BLOCK_LEVEL:
            total += 512.0
        else:
            missing = 8 - _popcount8(nd_u[nid, ND_MASK])
            total += missing * float(1 << (3 * (lv - 1)))
    return total


@njit(cache=True, nogil=True, inline="always")
def _emit(k, fill, coords, size, log_odds, observed, x, y, z, e, o, seen, lo, hi, occupied_only):
    """Append leaf (x, y, z, e) if it touches [lo, hi) (and, with ``occupied_only``, is
    observed with o > 0); returns the new count."""
    if occupied_only and not (seen and o > 0.0):
        return k
    if x >= hi[0] or y >= hi[1] or z >= hi[2] or x + e <= lo[0] or y + e <= lo[1] or z + e <= lo[2]:
        return k
    if fill:
        coords[k, 0], coords[k, 1], coords[k, 2] = x, y, z
        size[k] = e
        log_odds[k] = o if seen else 0.0
        observed[k] = seen
    return k + 1


@njit(cache=True, nogil=True)
def _block_leaves(bk_o, bk_w, b, n, ce, x0, y0, z0, observed_only, merge, lo, hi, fill, k,
                  coords, size, log_odds, observed, val, obs, uni, stack, occupied_only):
    """Leaves of one block: its cells, merged into aligned uniform cubes if ``merge``.

    A cube of 2^l cells merges when all its cells hold the same o and are all observed
    (or, listing unobserved space too, all unobserved).
    """
    levels = 0
    while (1 << levels) < n:
        levels += 1
    if not merge:
        levels = 0
    # Level 0: the cells.
    for c in range(n * n * n):
        w = bk_w[b, c]
        val[c] = bk_o[b, c] if w > 0 else 0.0
        obs[c] = w > 0
        uni[c] = True
    off = 0
    for lev in range(1, levels + 1):
        m = n >> lev
        mc = m << 1
        child_off = off
        off += mc * mc * mc
        for a in range(m):
            for bb in range(m):
                for c in range(m):
                    q0 = child_off + ((2 * a) * mc + 2 * bb) * mc + 2 * c
                    v = val[q0]
                    ob = obs[q0]
                    u = True
                    for d in range(8):
                        q = child_off + ((2 * a + ((d >> 2) & 1)) * mc + 2 * bb + ((d >> 1) & 1)) * mc \
                            + 2 * c + (d & 1)
                        u = u and uni[q] and val[q] == v and obs[q] == ob
                    p = off + (a * m + bb) * m + c
                    uni[p] = u
                    val[p] = v
                    obs[p] = ob
    # Top-down: emit uniform cubes, split the others. Stack entries: (level, a, b, c).
    top = 0
    if levels == 0:
        for a in range(n):
            for bb in range(n):
                for c in range(n):
                    q = (a * n + bb) * n + c
                    if obs[q] or not observed_only:
                        k = _emit(k, fill, coords, size, log_odds, observed, x0 + a * ce, y0 + bb * ce,
                                  z0 + c * ce, ce, val[q], obs[q], lo, hi, occupied_only)
        return k
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = levels, 0, 0, 0
    top = 1
    while top > 0:
        top -= 1
        lev, a, bb, c = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
        m = n >> lev
        base = 0
        for l2 in range(lev):
            side = n >> l2
            base += side * side * side
        p = base + (a * m + bb) * m + c
        if uni[p] or lev == 0:
            if obs[p] or not observed_only:
                e = ce << lev
                k = _emit(k, fill, coords, size, log_odds, observed, x0 + a * e, y0 + bb * e, z0 + c * e, e,
                          val[p], obs[p], lo, hi, occupied_only)
            continue
        for d in range(8):
            stack[top, 0] = lev - 1
            stack[top, 1] = 2 * a + ((d >> 2) & 1)
            stack[top, 2] = 2 * bb + ((d >> 1) & 1)
            stack[top, 3] = 2 * c + (d & 1)
            top += 1
    return k


@njit(cache=True, nogil=True, inline="always")
def _node_misses_box(nd_i, nid, lo, hi):
    """Whether node slot ``nid`` is unused or its cube misses the voxel box [lo, hi)."""
    lv = nd_i[nid, ND_LEVEL]
    if lv < 0:
        return True
    e = 1 << lv
    x, y, z = nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z]
    return (x * e >= hi[0] or y * e >= hi[1] or z * e >= hi[2]
            or (x + 1) * e <= lo[0] or (y + 1) * e <= lo[1] or (z + 1) * e <= lo[2])


@njit(cache=True, nogil=True)
def _leaf_pass(tree, observed_only, merge, lo, hi, fill, coords, size, log_odds, observed, occupied_only):
    """Count (fill=False) or write the leaves intersecting voxel box [lo, hi)."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    meta = tree.meta
    val = np.empty(585, np.float32)
    obs = np.empty(585, np.bool_)
    uni = np.empty(585, np.bool_)
    stack = np.empty((40, 4), np.int64)
    k = 0
    for nid in range(meta[M_NODES_HW]):
        if _node_misses_box(nd_i, nid, lo, hi):
            continue
        lv = nd_i[nid, ND_LEVEL]
        x, y, z = nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z]
        e = 1 << lv
        if lv == BLOCK_LEVEL and nd_i[nid, ND_BLOCK] >= 0:
            b = nd_i[nid, ND_BLOCK]
            if occupied_only and bk_f[b, BK_MAX] <= 0.0:
                continue  # no cell above 0
            s = bk_i[b, BK_SCALE]
            k = _block_leaves(bk_o, bk_w, b, 8 >> s, 1 << s, x * 8, y * 8, z * 8, observed_only, merge, lo, hi,
                              fill, k, coords, size, log_odds, observed, val, obs, uni, stack, occupied_only)
            continue
        w = nd_u[nid, ND_W]
        if observed_only and w == 0:
            continue
        o = nd_f[nid, ND_O]
        mask = nd_u[nid, ND_MASK]
        if mask == 0:
            k = _emit(k, fill, coords, size, log_odds, observed, x * e, y * e, z * e, e, o, w > 0, lo, hi,
                      occupied_only)
            continue
        h = e >> 1
        for c in range(8):
            if mask & (1 << c):
                continue
            cx_, cy_, cz_ = ot.child_coords(x, y, z, c)
            k = _emit(k, fill, coords, size, log_odds, observed, cx_ * h, cy_ * h, cz_ * h, h, o, w > 0, lo, hi,
                      occupied_only)
    return k


def leaves_arrays(tree, observed_only: bool, lo: np.ndarray, hi: np.ndarray, merge: bool = True,
                  occupied_only: bool = False):
    """(coords (N,3) int64, size (N,) int64, log_odds (N,) float32, observed (N,) bool).

    With ``occupied_only`` only observed leaves with o > 0 are listed.
    """
    lo = np.asarray(lo, np.int64)
    hi = np.asarray(hi, np.int64)
    e3 = np.zeros((0, 3), np.int64)
    e1 = np.zeros(0, np.int64)
    n = _leaf_pass(tree, observed_only, merge, lo, hi, False, e3, e1, np.zeros(0, np.float32), np.zeros(0, np.bool_),
                   occupied_only)
    coords = np.empty((n, 3), np.int64)
    size = np.empty(n, np.int64)
    log_odds = np.empty(n, np.float32)
    observed = np.empty(n, np.bool_)
    _leaf_pass(tree, observed_only, merge, lo, hi, True, coords, size, log_odds, observed, occupied_only)
    return coords, size, log_odds, observed


@njit(cache=True, nogil=True, inline="always")
def _put_cell(fill, coords, size, log_odds, k, x, y, z, e, o):
    if fill:
        coords[k, 0], coords[k, 1], coords[k, 2] = x, y, z
        size[k] = e
        log_odds[k] = o
    return k + 1


@njit(cache=True, nogil=True)
def _occupied_pass(tree, fill, coords, size, log_odds):
    """Count (fill=False) or write the observed cells with o > 0 (see occupied_leaves)."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    meta = tree.meta
    k = 0
    for nid in range(meta[M_NODES_HW]):
        lv = nd_i[nid, ND_LEVEL]
        if lv < 0:
            continue
        x, y, z = nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z]
        b = nd_i[nid, ND_BLOCK] if lv == BLOCK_LEVEL else -1
        if b >= 0:
            if bk_f[b, BK_MAX] <= 0.0:
                continue
            s = bk_i[b, BK_SCALE]
            n = 8 >> s
            ce = 1 << s
            for i in range(n):
                for j in range(n):
                    for kk in range(n):
                        c = (i * n + j) * n + kk
                        if bk_w[b, c] > 0 and bk_o[b, c] > 0.0:
                            k = _put_cell(fill, coords, size, log_odds, k, x * 8 + i * ce, y * 8 + j * ce,
                                          z * 8 + kk * ce, ce, bk_o[b, c])
            continue
        o = nd_f[nid, ND_O]
        if nd_u[nid, ND_W] == 0 or not o > 0.0:
            continue
        mask = nd_u[nid, ND_MASK]
        e = 1 << lv
        if mask == 0:
            k = _put_cell(fill, coords, size, log_odds, k, x * e, y * e, z * e, e, o)
            continue
        h = e >> 1
        for c in range(8):
            if not mask & (1 << c):  # octants without a child node hold the node's value
                cx_, cy_, cz_ = ot.child_coords(x, y, z, c)
                k = _put_cell(fill, coords, size, log_odds, k, cx_ * h, cy_ * h, cz_ * h, h, o)
    return k


def occupied_leaves(tree):
    """(coords (N,3) int64, size (N,) int64, log_odds (N,) float32) of the observed cells
    with o > 0: block cells (not merged) and the own regions of nodes."""
    n = _occupied_pass(tree, False, np.zeros((0, 3), np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32))
    coords = np.empty((n, 3), np.int64)
    size = np.empty(n, np.int64)
    log_odds = np.empty(n, np.float32)
    _occupied_pass(tree, True, coords, size, log_odds)
    return coords, size, log_odds


# One row of a node's observed leaves: min corner x, y, z and edge (finest voxels), and
# the block cell holding the value (-1: the node's own value).
LEAF_X, LEAF_Y, LEAF_Z, LEAF_EDGE, LEAF_CELL = range(5)
MAX_NODE_LEAVES = 512  # a block of 8^3 cells


@njit(cache=True, nogil=True, inline="always")
def _put_leaf(out, k, x0, y0, z0, e, cell):
    out[k, LEAF_X] = x0
    out[k, LEAF_Y] = y0
    out[k, LEAF_Z] = z0
    out[k, LEAF_EDGE] = e
    out[k, LEAF_CELL] = cell


@njit(cache=True, nogil=True, inline="always")
def _node_observed_leaves(nd_u, nd_i, bk_w, bk_i, nid, out):
    """Write the observed leaves that live node ``nid`` holds into ``out`` (512, 5); their count.

    A node with a block holds its observed cells; another observed node holds itself
    when it has no children, else its octants without a child node.
    """
    lv = nd_i[nid, ND_LEVEL]
    x, y, z = nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z]
    k = 0
    if lv == BLOCK_LEVEL and nd_i[nid, ND_BLOCK] >= 0:
        b = nd_i[nid, ND_BLOCK]
        s = bk_i[b, BK_SCALE]
        n = 8 >> s
        ce = 1 << s
        for i in range(n):
            for j in range(n):
                for kk in range(n):
                    c = (i * n + j) * n + kk
                    if bk_w[b, c] > 0:
                        _put_leaf(out, k, x * 8 + i * ce, y * 8 + j * ce, z * 8 + kk * ce, ce, c)
                        k += 1
        return k
    if nd_u[nid, ND_W] == 0:
        return 0
    e = 1 << lv
    mask = nd_u[nid, ND_MASK]
    if mask == 0:
        _put_leaf(out, 0, x * e, y * e, z * e, e, -1)
        return 1
    h = e >> 1
    for c in range(8):
        if not mask & (1 << c):
            cx_, cy_, cz_ = ot.child_coords(x, y, z, c)
            _put_leaf(out, k, cx_ * h, cy_ * h, cz_ * h, h, -1)
            k += 1
    return k


@njit(cache=True, nogil=True)
def observed_bounds(tree):
    """(lo (3,), hi (3,)) int64 voxel box of all observed data; lo > hi when none."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    meta = tree.meta
    n_side = meta[M_N]
    lo = np.full(3, n_side, np.int64)
    hi = np.zeros(3, np.int64)
    leaves = np.empty((MAX_NODE_LEAVES, 5), np.int64)
    for nid in range(meta[M_NODES_HW]):
        if nd_i[nid, ND_LEVEL] < 0:
            continue
        for q in range(_node_observed_leaves(nd_u, nd_i, bk_w, bk_i, nid, leaves)):
            for a in range(3):
                lo[a] = min(lo[a], leaves[q, a])
                hi[a] = max(hi[a], leaves[q, a] + leaves[q, LEAF_EDGE])
    return lo, hi


@njit(cache=True, nogil=True, inline="always")
def _paint(o_grid, w_grid, lo, c0x, c0y, c0z, e, o, w):
    gx, gy, gz = o_grid.shape
    x0 = max(c0x - lo[0], 0)
    y0 = max(c0y - lo[1], 0)
    z0 = max(c0z - lo[2], 0)
    x1 = min(c0x + e - lo[0], gx)
    y1 = min(c0y + e - lo[1], gy)
    z1 = min(c0z + e - lo[2], gz)
    for a in range(x0, x1):
        for b in range(y0, y1):
            for c in range(z0, z1):
                o_grid[a, b, c] = o
                w_grid[a, b, c] = w


@njit(cache=True, nogil=True)
def fill_dense(tree, lo, o_grid, obs_grid):
    """Paint every observed leaf into grids whose [0, 0, 0] is voxel ``lo``."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    meta = tree.meta
    gx, gy, gz = o_grid.shape
    hi = (lo[0] + gx, lo[1] + gy, lo[2] + gz)
    leaves = np.empty((MAX_NODE_LEAVES, 5), np.int64)
    for nid in range(meta[M_NODES_HW]):
        if _node_misses_box(nd_i, nid, lo, hi):
            continue
        b = nd_i[nid, ND_BLOCK]
        for q in range(_node_observed_leaves(nd_u, nd_i, bk_w, bk_i, nid, leaves)):
            c = leaves[q, LEAF_CELL]
            _paint(o_grid, obs_grid, lo, leaves[q, LEAF_X], leaves[q, LEAF_Y], leaves[q, LEAF_Z],
                   leaves[q, LEAF_EDGE], bk_o[b, c] if c >= 0 else nd_f[nid, ND_O], True)


@njit(cache=True, nogil=True)
def max_in_box(tree, lo, hi):
    """Max o over finest voxels in [lo, hi) (voxel units, inside the cube); unobserved = 0."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    k_top = meta[M_K]
    stack = np.empty(8 * (k_top + 1) + 8, np.int64)
    top = 0
    stack[top] = ot.find_node(dense, linfo, hkeys, hvals, meta, k_top, 0, 0, 0)
    top += 1
    best = -np.inf
    while top > 0:
        top -= 1
        nid = stack[top]
        lv = nd_i[nid, ND_LEVEL]
        x, y, z = nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z]
        e = 1 << lv
        x0, y0, z0 = x * e, y * e, z * e
        if x0 >= hi[0] or y0 >= hi[1] or z0 >= hi[2] or x0 + e <= lo[0] or y0 + e <= lo[1] or z0 + e <= lo[2]:
            continue
        if (x0 >= lo[0] and y0 >= lo[1] and z0 >= lo[2]
                and x0 + e <= hi[0] and y0 + e <= hi[1] and z0 + e <= hi[2]):
            m = nd_f[nid, ND_MAX]
            if nd_u[nid, ND_UNOBS] and m < 0.0:
                m = 0.0
            best = max(best, m)
            continue
        if lv == BLOCK_LEVEL:
            b = nd_i[nid, ND_BLOCK]
            if b < 0:
                best = max(best, nd_f[nid, ND_O] if nd_u[nid, ND_W] > 0 else 0.0)
                continue
            s = bk_i[b, BK_SCALE]
            n = 8 >> s
            ce = 1 << s
            for i in range(n):
                cx0 = x0 + i * ce
                if cx0 >= hi[0] or cx0 + ce <= lo[0]:
                    continue
                for j in range(n):
                    cy0 = y0 + j * ce
                    if cy0 >= hi[1] or cy0 + ce <= lo[1]:
                        continue
                    for kk in range(n):
                        cz0 = z0 + kk * ce
                        if cz0 >= hi[2] or cz0 + ce <= lo[2]:
                            continue
                        c = (i * n + j) * n + kk
                        best = max(best, bk_o[b, c] if bk_w[b, c] > 0 else 0.0)
            continue
        mask = nd_u[nid, ND_MASK]
        h = e >> 1
        own = nd_f[nid, ND_O] if nd_u[nid, ND_W] > 0 else 0.0
        for c in range(8):
            cx_, cy_, cz_ = ot.child_coords(x, y, z, c)
            if (cx_ * h >= hi[0] or cy_ * h >= hi[1] or cz_ * h >= hi[2] or (cx_ + 1) * h <= lo[0]
                    or (cy_ + 1) * h <= lo[1] or (cz_ + 1) * h <= lo[2]):
                continue
            if mask & (1 << c):
                stack[top] = ot.find_node(dense, linfo, hkeys, hvals, meta, lv - 1, cx_, cy_, cz_)
                top += 1
            else:
                best = max(best, own)
    return best


@njit(cache=True, nogil=True)
def _segment_free(nd_f, nd_u, nd_i, bk_o, bk_w, bk_i, bk_c, dense, linfo, hkeys, hvals, meta, ax, ay, az,
                  bx, by, bz, threshold, per_count):
    """Whether every finest voxel the segment a-b (voxel units) crosses is observed with
    o < threshold + per_count x c, c its free-only count (the map's free-only cap where
    the count is ``FO_CLOSED``: a closed or merged value whose share is not known)."""
    counted = per_count != 0.0
    cap = meta[M_FO_CAP]
    n_side = meta[M_N]
    for v in (ax, ay, az, bx, by, bz):
        if not (v >= 0.0 and v < n_side):
            return False
    p = (ax, ay, az)
    d = (bx - ax, by - ay, bz - az)
    vx, vy, vz = int(ax), int(ay), int(az)
    ex, ey, ez = int(bx), int(by), int(bz)
    cur = np.array([vx, vy, vz], np.int64)
    step = np.zeros(3, np.int64)
    t_max = np.full(3, np.inf)
    t_delta = np.full(3, np.inf)
    for a in range(3):
        if d[a] > 0:
            step[a] = 1
            t_max[a] = (cur[a] + 1 - p[a]) / d[a]
            t_delta[a] = 1.0 / d[a]
        elif d[a] < 0:
            step[a] = -1
            t_max[a] = (p[a] - cur[a]) / -d[a]
            t_delta[a] = -1.0 / d[a]
    for _ in range(3 * n_side + 3):
        if counted:
            o, w, c = ot.voxel_value_count(nd_f, nd_u, nd_i, bk_o, bk_w, bk_i, bk_c, dense, linfo, hkeys, hvals,
                                           meta, cur[0], cur[1], cur[2])
            if w == 0 or o >= threshold + per_count * (cap if c == FO_CLOSED else c):
                return False
        else:
            o, w = ot.voxel_value(nd_f, nd_u, nd_i, bk_o, bk_w, bk_i, dense, linfo, hkeys, hvals, meta,
                                  cur[0], cur[1], cur[2])
            if w == 0 or o >= threshold:
                return False
        if cur[0] == ex and cur[1] == ey and cur[2] == ez:
            return True
        a = 0
        if t_max[1] < t_max[a]:
            a = 1
        if t_max[2] < t_max[a]:
            a = 2
        if t_max[a] > 1.0:
            return True
        cur[a] += step[a]
        if cur[a] < 0 or cur[a] >= n_side:
            return True
        t_max[a] += t_delta[a]
    return True


@njit(parallel=True, cache=True, nogil=True)
def segments_free(tree, a, b, origin, voxel_size, threshold, per_count, out):
    """:func:`_segment_free` for many world-space segments a[i] -> b[i] (m)."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    bk_c = tree.block_counts
    for i in prange(a.shape[0]):
        out[i] = _segment_free(nd_f, nd_u, nd_i, bk_o, bk_w, bk_i, bk_c, dense, linfo, hkeys, hvals, meta,
                               (a[i, 0] - origin[0]) / voxel_size, (a[i, 1] - origin[1]) / voxel_size,
                               (a[i, 2] - origin[2]) / voxel_size, (b[i, 0] - origin[0]) / voxel_size,
                               (b[i, 1] - origin[1]) / voxel_size, (b[i, 2] - origin[2]) / voxel_size,
                               threshold, per_count)


@njit(cache=True, nogil=True, inline="always")
def _voxel_region(nd_f, nd_u, nd_i, dense, linfo, hkeys, hvals, meta, vx, vy, vz):
    """Where voxel (vx, vy, vz) takes its value from (as :func:`~octree.voxel_value`).

    Returns (level, block, o, w): the block (id >= 0) holding the voxel, level 3; or
    block -1 and the value (o, w) of the whole cube at ``level`` around the voxel (a
    node's own region: no finer node lies inside it).
    """
    nid = ot.find_node(dense, linfo, hkeys, hvals, meta, BLOCK_LEVEL, vx >> 3, vy >> 3, vz >> 3)
    if nid >= 0:
        bid = nd_i[nid, ND_BLOCK]
        if bid >= 0:
            return BLOCK_LEVEL, bid, np.float32(0.0), np.uint8(0)
        return BLOCK_LEVEL, -1, nd_f[nid, ND_O], nd_u[nid, ND_W]
    top = meta[M_K]
    for lv in range(BLOCK_LEVEL + 1, top + 1):
        nid = ot.find_node(dense, linfo, hkeys, hvals, meta, lv, vx >> lv, vy >> lv, vz >> lv)
        if nid >= 0:  # the voxel's octant one level down has no node: the own region
            return lv - 1, -1, nd_f[nid, ND_O], nd_u[nid, ND_W]
    return top, -1, np.float32(0.0), np.uint8(0)


@njit(cache=True, nogil=True, inline="always")
def _exit_depth(c_W, dx, dy, dz, origin, voxel_size, level, x, y, z):
    """Camera depth at which the ray c_W + z d leaves the cube (level, x, y, z)."""
    e = voxel_size * (1 << level)
    best = np.inf
    for a in range(3):
        d = dx if a == 0 else (dy if a == 1 else dz)
        cell = x if a == 0 else (y if a == 1 else z)
        if d > 0.0:
            best = min(best, (origin[a] + (cell + 1) * e - c_W[a]) / d)
        elif d < 0.0:
            best = min(best, (origin[a] + cell * e - c_W[a]) / d)
    return best


@njit(parallel=True, cache=True, nogil=True)
def first_occupied_depth(tree, camera, rows, cols, z_max, origin, voxel_size, z_min, threshold, out):
    """Camera depth z (m) of the first voxel with o > ``threshold`` along pixel rays.

    Ray i goes through pixel (rows[i], cols[i]) of ``camera`` (a
    :class:`~pdcmap.mapping.camera.Camera`) from depth ``z_min`` to ``z_max[i]``,
    sampled once per voxel edge of path length; ``out[i]`` is the depth of the first
    observed voxel above the threshold, or inf where there is none. Unobserved space and
    space outside the cube do not stop a ray.
    """
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    R_WC, c_W = camera.R_WC, camera.c_W
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    n_side = meta[M_N]
    for i in prange(rows.shape[0]):
        # World direction of the ray per metre of camera depth.
        xc = (cols[i] - cx) / fx
        yc = (rows[i] - cy) / fy
        dx = R_WC[0, 0] * xc + R_WC[0, 1] * yc + R_WC[0, 2]
        dy = R_WC[1, 0] * xc + R_WC[1, 1] * yc + R_WC[1, 2]
        dz = R_WC[2, 0] * xc + R_WC[2, 1] * yc + R_WC[2, 2]
        step = voxel_size / np.sqrt(dx * dx + dy * dy + dz * dz)
        z = z_min
        hit = np.inf
        last = (-1, -1, -1)
        # The region of the last lookup: a cube (level, x, y, z) read from one block
        # (r_block >= 0), or where no voxel can stop the ray; voxels inside it need no
        # index lookup, and samples well inside a region of the second kind not even
        # their voxel (they still advance z one step at a time: the same samples).
        r_lv, r_x, r_y, r_z, r_block = -1, 0, 0, 0, -1
        while z <= z_max[i]:
            vx = int(np.floor((c_W[0] + z * dx - origin[0]) / voxel_size))
            vy = int(np.floor((c_W[1] + z * dy - origin[1]) / voxel_size))
            vz = int(np.floor((c_W[2] + z * dz - origin[2]) / voxel_size))
            if (vx, vy, vz) != last and 0 <= vx < n_side and 0 <= vy < n_side and 0 <= vz < n_side:
                if not (r_lv >= 0 and (vx >> r_lv) == r_x and (vy >> r_lv) == r_y and (vz >> r_lv) == r_z):
                    r_lv, r_block, o, w = _voxel_region(nd_f, nd_u, nd_i, dense, linfo, hkeys, hvals, meta,
                                                        vx, vy, vz)
                    if r_block < 0 and w > 0 and o > threshold:
                        hit = z
                        break
                    clear = r_block < 0 or bk_f[r_block, BK_MAX] <= threshold
                    if clear:  # grow to the coarsest ancestor whose maximum cannot stop the ray
                        r_block = -1
                        lv = r_lv + 1
                        while lv <= meta[M_K]:
                            nid = ot.find_node(dense, linfo, hkeys, hvals, meta, lv, vx >> lv, vy >> lv, vz >> lv)
                            if nid < 0 or nd_f[nid, ND_MAX] > threshold:
                                break
                            r_lv = lv
                            lv += 1
                    r_x, r_y, r_z = vx >> r_lv, vy >> r_lv, vz >> r_lv
                    if clear:
                        z_skip = _exit_depth(c_W, dx, dy, dz, origin, voxel_size, r_lv, r_x, r_y, r_z) - 1e-6 * step
                        last = (vx, vy, vz)
                        z += step
                        while z < z_skip and z <= z_max[i]:
                            z += step
                        continue
                if r_block >= 0:
                    sc = bk_i[r_block, BK_SCALE]
                    n = 8 >> sc
                    c = ((((vx & 7) >> sc) * n) + ((vy & 7) >> sc)) * n + ((vz & 7) >> sc)
                    if bk_w[r_block, c] > 0 and bk_o[r_block, c] > threshold:
                        hit = z
                        break
            last = (vx, vy, vz)
            z += step
        out[i] = hit
