"""Volumes kept up to date as the map changes, as exact voxel counts.

A *cell predicate* selects observed cells by their log-odds o: ``BELOW`` (o < threshold;
free space at a probability threshold) or ``ABOVE`` (o > threshold; occupied space for
threshold 0). Two counters use it:

- :class:`VolumeCounter`: the number of finest voxels of one map that satisfy a
  predicate (``OccupancyMap.free_volume`` and friends);
- :class:`OverlapCounter`: the number of finest voxels that satisfy one predicate in a
  map *and* another in a second map on the same grid (correct free space: free in the
  evaluated map and in the reference), and of each alone.

A counter has its predicates *watched* by the octrees (:meth:`Octree.watch
<pdcmap.mapping.octree.Octree.watch>`): the integrator then keeps, per block, the bit
mask of the voxels that satisfy each one, and stamps the tiles (aligned cubes of 2^4
voxels) where the answer of some voxel flipped. The counter keeps one exact integer
count per tile and, when asked, recounts only the tiles flipped since it last looked,
so its totals equal a full scan of the maps exactly. Recounting a tile walks the
octrees over it together: uniform nodes count at their size, pairs of blocks through
their masks (one AND and popcount per 64 voxels).
"""

from __future__ import annotations

import numpy as np

from pdcmap._numba import njit
from pdcmap.mapping import octree as ot
from pdcmap.mapping.octree import (ABOVE, BELOW, BLOCK_LEVEL, M_K, M_TILE_LEVEL, ND_BLOCK, ND_MASK, ND_O, ND_W,
                                   Octree, hit)

__all__ = ["ABOVE", "BELOW", "OverlapCounter", "VolumeCounter", "count_tiles", "free_overlap"]

# States of one map over a cube in the joint walk: a node id (>= 0, the node exists at
# the cube's level and has parts there), or the whole cube uniformly outside / inside
# the predicate.
_NONE, _ALL = -1, -2


# ------------------------------------------------------------------ counting cubes

@njit(cache=True, nogil=True, inline="always")
def _node_state(nd_f, nd_u, nd_i, mode, threshold, nid, lv):
    """State of node ``nid`` (level ``lv``) over its cube: its id if it has parts there
    (children or a block), else _ALL / _NONE from its value."""
    if (nd_i[nid, ND_BLOCK] >= 0) if lv == BLOCK_LEVEL else (nd_u[nid, ND_MASK] != 0):
        return np.int64(nid)
    return np.int64(_ALL if hit(nd_f[nid, ND_O], nd_u[nid, ND_W], mode, threshold) else _NONE)


@njit(cache=True, nogil=True, inline="always")
def _cube_state(nd_f, nd_u, nd_i, dense, linfo, hkeys, hvals, meta, mode, threshold, level, x, y, z):
    """A map's state over cube (level, x, y, z): its node there, or _NONE / _ALL from the
    value of the finest node above (the cube then lies in that node's own region)."""
    top = meta[M_K]
    for lv in range(level, top + 1):
        sh = lv - level
        nid = ot.find_node(dense, linfo, hkeys, hvals, meta, lv, x >> sh, y >> sh, z >> sh)
        if nid >= 0:
            if lv == level:
                return _node_state(nd_f, nd_u, nd_i, mode, threshold, nid, lv)
            return np.int64(_ALL if hit(nd_f[nid, ND_O], nd_u[nid, ND_W], mode, threshold) else _NONE)
    return np.int64(_NONE)


@njit(cache=True, nogil=True, inline="always")
def _child_state(nd_f, nd_u, nd_i, dense, linfo, hkeys, hvals, meta, mode, threshold, state, lv, cx, cy, cz, c):
    """State of child octant ``c`` (at (lv - 1, cx, cy, cz)) of a cube in ``state``."""
    if state < 0:
        return state
    if nd_u[state, ND_MASK] & (1 << c):
        cid = ot.find_node(dense, linfo, hkeys, hvals, meta, lv - 1, cx, cy, cz)
        return _node_state(nd_f, nd_u, nd_i, mode, threshold, cid, lv - 1)
    return np.int64(_ALL if hit(nd_f[state, ND_O], nd_u[state, ND_W], mode, threshold) else _NONE)


@njit(cache=True, nogil=True)
def _count_cubes(a_nd_f, a_nd_u, a_nd_i, a_dense, a_linfo, a_hkeys, a_hvals, a_meta, a_masks, a_counts, a_mode,
                 a_thr, b_nd_f, b_nd_u, b_nd_i, b_dense, b_linfo, b_hkeys, b_hvals, b_meta, b_masks, b_counts,
                 b_mode, b_thr, with_b, want_b, tiles, out):
    """Per tile: voxels satisfying A's predicate in map A and B's in map B, A's alone, B's alone.

    ``tiles`` are ids of tiles at ``a_meta[M_TILE_LEVEL]``; row q of ``out`` (n, 3) gets
    the three counts of ``tiles[q]``. Without ``with_b`` map B is not read (taken as
    satisfied everywhere: the first two counts are A's); the third count is only made
    with ``want_b`` (0 otherwise). Both octrees are walked together down to where each
    is uniform over a cube, or to pairs of blocks (bit masks).
    """
    t = a_meta[M_TILE_LEVEL]
    side = np.int64(1) << (a_meta[M_K] - t)
    stack = np.empty((8 * (a_meta[M_K] + 2), 6), np.int64)
    for q in range(tiles.shape[0]):
        tid = tiles[q]
        tx = tid // (side * side)
        ty = (tid // side) % side
        tz = tid % side
        sa = _cube_state(a_nd_f, a_nd_u, a_nd_i, a_dense, a_linfo, a_hkeys, a_hvals, a_meta, a_mode, a_thr, t,
                         tx, ty, tz)
        sb = np.int64(_ALL)
        if with_b:
            sb = _cube_state(b_nd_f, b_nd_u, b_nd_i, b_dense, b_linfo, b_hkeys, b_hvals, b_meta, b_mode, b_thr, t,
                             tx, ty, tz)
        n_both = np.int64(0)
        n_a = np.int64(0)
        n_b = np.int64(0)
        stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4], stack[0, 5] = t, tx, ty, tz, sa, sb
        top = 1
        while top > 0:
            top -= 1
            lv, x, y, z, sa, sb = (stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4],
                                   stack[top, 5])
            if sa < 0 and sb < 0:  # both uniform over the cube
                vol = np.int64(1) << (3 * lv)
                if sa == _ALL:
                    n_a += vol
                    if sb == _ALL:
                        n_both += vol
                if sb == _ALL:
                    n_b += vol
                continue
            if lv == BLOCK_LEVEL:
                # A node state at block level has a block; the other side may be uniform.
                ba = a_nd_i[sa, ND_BLOCK] if sa >= 0 else -1
                bb = b_nd_i[sb, ND_BLOCK] if sb >= 0 else -1
                ca = a_counts[ba] if ba >= 0 else (512 if sa == _ALL else 0)
                cb = b_counts[bb] if bb >= 0 else (512 if sb == _ALL else 0)
                n_a += ca
                n_b += cb
                if ba >= 0 and bb >= 0:
                    for i in range(8):
                        n_both += ot.popcount(a_masks[ba, i] & b_masks[bb, i])
                elif ba >= 0:
                    n_both += ca if sb == _ALL else 0
                else:
                    n_both += cb if sa == _ALL else 0
                continue
            for c in range(8):
                cx, cy, cz = ot.child_coords(x, y, z, c)
                ca = _child_state(a_nd_f, a_nd_u, a_nd_i, a_dense, a_linfo, a_hkeys, a_hvals, a_meta, a_mode,
                                  a_thr, sa, lv, cx, cy, cz, c)
                cb = _child_state(b_nd_f, b_nd_u, b_nd_i, b_dense, b_linfo, b_hkeys, b_hvals, b_meta, b_mode,
                                  b_thr, sb, lv, cx, cy, cz, c)
                if ca == _NONE and (cb == _NONE or not want_b):
                    continue  # adds nothing to any wanted count
                stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = lv - 1, cx, cy, cz
                stack[top, 4], stack[top, 5] = ca, cb
                top += 1
        out[q, 0] = n_both
        out[q, 1] = n_a
        out[q, 2] = n_b if want_b else 0


def _map_args(tree: Octree, mode: int, threshold: float) -> tuple:
    p = tree.watch(mode, threshold)
    return (tree.nd_f, tree.nd_u, tree.nd_i, tree.dense, tree.linfo, tree.hkeys, tree.hvals, tree.meta,
            tree.watch_masks[p], tree.watch_counts[p], int(mode), float(threshold))


def count_tiles(tree: Octree, mode: int, threshold: float, tiles: np.ndarray,
                other: Octree | None = None, other_mode: int = BELOW, other_threshold: float = 0.0,
                other_alone: bool = False) -> np.ndarray:
    """Voxels of each tile (ids, see :class:`~pdcmap.mapping.octree.Changes`) that satisfy
    the predicate in ``tree`` (and, given ``other``, the other predicate in ``other``).

    Returns
    -------
    (n, 3) int64
        Per tile: voxels satisfying both predicates (``tree``'s alone without
        ``other``), ``tree``'s predicate, and ``other``'s (only with ``other_alone``,
        else 0).
    """
    tiles = np.ascontiguousarray(tiles, np.int64)
    out = np.zeros((tiles.shape[0], 3), np.int64)
    if tiles.shape[0] == 0:
        return out
    a = _map_args(tree, mode, threshold)
    if other is None:
        b, with_b = a, False
    else:
        b, with_b = _map_args(other, other_mode, other_threshold), True
    _count_cubes(*a, *b, with_b, with_b and other_alone, tiles, out)
    return out


# ------------------------------------------------------------------ counters

class _TileCounter:
    """Per-tile counts and their totals, recounted where the predicates flipped.

    ``watched`` holds (tree, mode, threshold) of each octree and its predicate.
    """

    def __init__(self, watched: tuple[tuple[Octree, int, float], ...]):
        self.trees = tuple(w[0] for w in watched)
        self._watch = [(tree, tree.watch(mode, threshold)) for tree, mode, threshold in watched]
        self.tile_counts = np.zeros((self.trees[0].tile_stamp.shape[0], 3), np.int64)
        self.totals = np.zeros(3, np.int64)
        self.seen = [-1] * len(self.trees)

    def _count(self, tiles: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def update(self) -> np.ndarray:
        """The three totals now (see :func:`count_tiles`): recounts the tiles flipped
        since the last call."""
        stamps = [t.change_stamp for t in self.trees]
        if stamps != self.seen:
            changed = None
            for (tree, p), seen in zip(self._watch, self.seen):
                flipped = tree.watch_flips[p] > seen
                changed = flipped if changed is None else changed | flipped
            tiles = np.flatnonzero(changed)
            new = self._count(tiles)
            self.totals += new.sum(axis=0) - self.tile_counts[tiles].sum(axis=0)
            self.tile_counts[tiles] = new
            self.seen = stamps
        return self.totals

    def voxels(self) -> int:
        """Voxels satisfying every predicate, now."""
        return int(self.update()[0])


class VolumeCounter(_TileCounter):
    """Finest voxels of one map's octree whose cell satisfies (mode, threshold).

    Parameters
    ----------
    tree : Octree
    mode : {BELOW, ABOVE}
        Observed cells with o < threshold, or with o > threshold.
    threshold : float
        Log-odds.
    """

    def __init__(self, tree: Octree, mode: int, threshold: float):
        super().__init__(((tree, mode, threshold),))
        self.mode = int(mode)
        self.threshold = float(threshold)

    def _count(self, tiles: np.ndarray) -> np.ndarray:
        return count_tiles(self.trees[0], self.mode, self.threshold, tiles)


class OverlapCounter(_TileCounter):
    """Finest voxels satisfying (mode_a, threshold_a) in one octree and (mode_b,
    threshold_b) in another of the same size (e.g. free in both maps); also those
    satisfying the first alone (:meth:`voxels_a`) and, with ``count_b``, the second
    alone (:meth:`voxels_b`), in the same walk.

    Raises
    ------
    ValueError
        If the octrees differ in size.
    """

    def __init__(self, tree_a: Octree, mode_a: int, threshold_a: float, tree_b: Octree, mode_b: int,
                 threshold_b: float, count_b: bool = False):
        if tree_a.size_voxels != tree_b.size_voxels:
            raise ValueError(f"maps of {tree_a.size_voxels} and {tree_b.size_voxels} voxels cannot be overlaid")
        super().__init__(((tree_a, mode_a, threshold_a), (tree_b, mode_b, threshold_b)))
        self.a = (int(mode_a), float(threshold_a))
        self.b = (int(mode_b), float(threshold_b))
        self.count_b = bool(count_b)

    def _count(self, tiles: np.ndarray) -> np.ndarray:
        return count_tiles(self.trees[0], *self.a, tiles, self.trees[1], *self.b, other_alone=self.count_b)

    def voxels_a(self) -> int:
        """Voxels satisfying the first predicate in the first octree, now."""
        return int(self.update()[1])

    def voxels_b(self) -> int:
        """Voxels satisfying the second predicate in the second octree, now (needs ``count_b``)."""
        if not self.count_b:
            raise ValueError("this counter was made without count_b")
        return int(self.update()[2])


def free_overlap(map_a, threshold_a: float, map_b, threshold_b: float, count_b: bool = False) -> OverlapCounter:
    """An :class:`OverlapCounter` of the voxels free in both of two
    :class:`~pdcmap.mapping.OccupancyMap` s: observed with o < ``threshold_a`` in
    ``map_a`` and with o < ``threshold_b`` in ``map_b`` (log-odds).

    The maps must share their grid (voxel size and origin); only their sizes are
    checked here.
    """
    return OverlapCounter(map_a._tree, BELOW, threshold_a, map_b._tree, BELOW, threshold_b, count_b=count_b)
