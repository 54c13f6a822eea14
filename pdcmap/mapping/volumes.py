"""Volumes kept up to date as the map changes, as exact voxel counts.

A *cell predicate* selects observed cells by their log-odds o: ``BELOW`` (o < threshold;
free space at a probability threshold) or ``ABOVE`` (o > threshold; occupied space for
threshold 0). Two counters use it:

- :class:`VolumeCounter`: the number of finest voxels of one map that satisfy a
  predicate (``OccupancyMap.free_volume`` and friends);
- :class:`OverlapCounter`: the number of finest voxels that satisfy one predicate in a
  map *and* another in a second map on the same grid (correct free space: free in the
  evaluated map and in the reference).

Both keep one exact integer count per *tile* (an aligned cube of 2^5 voxels, see
:class:`~pdcmap.mapping.octree.Changes`) and, when asked, recount only the tiles the
integrator stamped since they last looked; the totals are the sums of the tiles, so
they equal a full scan of the maps exactly. Recounting a tile walks both octrees over
it together: uniform nodes count at their size, pairs of blocks through per-block
bit masks of the cells that satisfy the predicate (one bit per finest voxel, 512 a
block, refreshed only for blocks whose change stamp moved; :class:`BlockMasks`, shared
by every counter of a map and predicate).
"""

from __future__ import annotations

import weakref

import numpy as np
from numba import njit, prange

from pdcmap.mapping import octree as ot
from pdcmap.mapping.octree import (BK_NODE, BK_SCALE, BLOCK_LEVEL, M_BLOCKS_HW, M_K, M_TILE_LEVEL, ND_BLOCK,
                                   ND_MASK, ND_O, ND_W, Octree)

#: Predicate modes: observed cells with o < threshold, or with o > threshold.
BELOW, ABOVE = 0, 1

# States of one map over a cube in the joint walk: a node id (>= 0, the node exists at
# the cube's level and has parts there), or the whole cube uniformly outside / inside
# the predicate.
_NONE, _ALL = -1, -2


# ------------------------------------------------------------------ block masks

@njit(cache=True, inline="always")
def _hit(o, w, mode, threshold):
    """Whether a cell (o, w) satisfies the predicate (mode, threshold)."""
    if w == 0:
        return False
    return o < threshold if mode == BELOW else o > threshold


@njit(cache=True, inline="always")
def _popcount(x):
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return np.int64((x * np.uint64(0x0101010101010101)) >> np.uint64(56))


@njit(cache=True, inline="always")
def _block_mask(bk_o, bk_w, b, s, mode, threshold, masks):
    """Bits of the finest voxels of block ``b`` (scale ``s``) whose cell satisfies the predicate.

    Voxel (i, j, k) of the block is bit 8 j + k of word i. Returns the number of bits set.
    """
    n = 8 >> s
    e = 1 << s
    run = np.uint64((1 << e) - 1)
    count = 0
    for i in range(8):
        masks[b, i] = np.uint64(0)
    for a in range(n):
        for bb in range(n):
            base = (a * n + bb) * n
            row = np.uint64(0)
            for c in range(n):
                if _hit(bk_o[b, base + c], bk_w[b, base + c], mode, threshold):
                    row |= run << np.uint64(c * e)
            if row == np.uint64(0):
                continue
            for dj in range(e):
                shifted = row << np.uint64(8 * (bb * e + dj))
                for di in range(e):
                    masks[b, a * e + di] |= shifted
            count += _popcount(row) * e * e
    return count


@njit(cache=True, parallel=True)
def _refresh_masks(bk_o, bk_w, bk_i, bk_stamp, n_blocks, mode, threshold, masks, counts, seen_stamp, seen_node):
    for b in prange(n_blocks):
        node = bk_i[b, BK_NODE]
        if node < 0 or (seen_stamp[b] == bk_stamp[b] and seen_node[b] == node):
            continue
        counts[b] = _block_mask(bk_o, bk_w, b, bk_i[b, BK_SCALE], mode, threshold, masks)
        seen_stamp[b] = bk_stamp[b]
        seen_node[b] = node


class BlockMasks:
    """Per-block bit masks (and counts) of the finest voxels that satisfy a predicate.

    One per octree and predicate (:func:`block_masks`); :meth:`refresh` recomputes the
    blocks whose change stamp (or owner) moved since it last saw them.
    """

    def __init__(self, tree: Octree, mode: int, threshold: float):
        self.tree = tree
        self.mode = int(mode)
        self.threshold = float(threshold)
        self.masks = np.zeros((0, 8), np.uint64)
        self.counts = np.zeros(0, np.int64)
        self.seen_stamp = np.zeros(0, np.int32)
        self.seen_node = np.zeros(0, np.int32)
        self._refreshed = None

    def _grow(self, cap: int) -> None:
        n = self.masks.shape[0]
        if cap <= n:
            return
        for name, fill in (("masks", 0), ("counts", 0), ("seen_stamp", -1), ("seen_node", -1)):
            old = getattr(self, name)
            new = np.full((cap,) + old.shape[1:], fill, old.dtype)
            new[:n] = old
            setattr(self, name, new)

    def refresh(self) -> None:
        """Bring every live block's mask up to date (a no-op when nothing changed)."""
        tree = self.tree
        key = (tree.change_stamp, tree.bk_o.shape[0], int(tree.meta[M_BLOCKS_HW]))
        if key == self._refreshed:
            return
        self._grow(tree.bk_o.shape[0])
        _refresh_masks(tree.bk_o, tree.bk_w, tree.bk_i, tree.bk_stamp, int(tree.meta[M_BLOCKS_HW]), self.mode,
                       self.threshold, self.masks, self.counts, self.seen_stamp, self.seen_node)
        self._refreshed = key


_MASKS: "weakref.WeakKeyDictionary[Octree, dict]" = weakref.WeakKeyDictionary()


def block_masks(tree: Octree, mode: int, threshold: float) -> BlockMasks:
    """The shared, refreshed :class:`BlockMasks` of ``tree`` for a predicate."""
    per_tree = _MASKS.setdefault(tree, {})
    key = (int(mode), float(threshold))
    masks = per_tree.get(key)
    if masks is None:
        masks = per_tree[key] = BlockMasks(tree, mode, threshold)
    masks.refresh()
    return masks


# ------------------------------------------------------------------ counting cubes

@njit(cache=True, inline="always")
def _node_state(nd_f, nd_u, nd_i, mode, threshold, nid, lv):
    """State of node ``nid`` (level ``lv``) over its cube: its id if it has parts there
    (children or a block), else _ALL / _NONE from its value."""
    if (nd_i[nid, ND_BLOCK] >= 0) if lv == BLOCK_LEVEL else (nd_u[nid, ND_MASK] != 0):
        return np.int64(nid)
    return np.int64(_ALL if _hit(nd_f[nid, ND_O], nd_u[nid, ND_W], mode, threshold) else _NONE)


@njit(cache=True, inline="always")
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
            return np.int64(_ALL if _hit(nd_f[nid, ND_O], nd_u[nid, ND_W], mode, threshold) else _NONE)
    return np.int64(_NONE)


@njit(cache=True, inline="always")
def _child_state(nd_f, nd_u, nd_i, dense, linfo, hkeys, hvals, meta, mode, threshold, state, lv, cx, cy, cz, c):
    """State of child octant ``c`` (at (lv - 1, cx, cy, cz)) of a cube in ``state``."""
    if state < 0:
        return state
    if nd_u[state, ND_MASK] & (1 << c):
        cid = ot.find_node(dense, linfo, hkeys, hvals, meta, lv - 1, cx, cy, cz)
        return _node_state(nd_f, nd_u, nd_i, mode, threshold, cid, lv - 1)
    return np.int64(_ALL if _hit(nd_f[state, ND_O], nd_u[state, ND_W], mode, threshold) else _NONE)


@njit(cache=True)
def _count_cubes(a_nd_f, a_nd_u, a_nd_i, a_dense, a_linfo, a_hkeys, a_hvals, a_meta, a_masks, a_counts, a_mode,
                 a_thr, b_nd_f, b_nd_u, b_nd_i, b_dense, b_linfo, b_hkeys, b_hvals, b_meta, b_masks, b_counts,
                 b_mode, b_thr, single, tiles, out):
    """Voxels of each tile satisfying A's predicate in map A and B's in map B.

    With ``single`` only map A is counted (B is taken as satisfied everywhere).
    ``tiles`` are ids of tiles at ``a_meta[M_TILE_LEVEL]``; counts go to ``out``.
    """
    t = a_meta[M_TILE_LEVEL]
    side = np.int64(1) << (a_meta[M_K] - t)
    k_top = a_meta[M_K]
    stack = np.empty((8 * (k_top + 2), 6), np.int64)
    for q in range(tiles.shape[0]):
        tid = tiles[q]
        tx = tid // (side * side)
        ty = (tid // side) % side
        tz = tid % side
        sa = _cube_state(a_nd_f, a_nd_u, a_nd_i, a_dense, a_linfo, a_hkeys, a_hvals, a_meta, a_mode, a_thr, t, tx, ty, tz)
        sb = np.int64(_ALL)
        if not single:
            sb = _cube_state(b_nd_f, b_nd_u, b_nd_i, b_dense, b_linfo, b_hkeys, b_hvals, b_meta, b_mode, b_thr, t,
                             tx, ty, tz)
        total = np.int64(0)
        top = 0
        stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4], stack[0, 5] = t, tx, ty, tz, sa, sb
        top = 1
        while top > 0:
            top -= 1
            lv, x, y, z, sa, sb = (stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4],
                                   stack[top, 5])
            if sa == _NONE or sb == _NONE:
                continue
            if sa == _ALL and sb == _ALL:
                total += np.int64(1) << (3 * lv)
                continue
            if lv == BLOCK_LEVEL:
                # A node state at block level has a block; the other side may be uniform.
                ba = a_nd_i[sa, ND_BLOCK] if sa >= 0 else -1
                bb = b_nd_i[sb, ND_BLOCK] if sb >= 0 else -1
                if ba >= 0 and bb >= 0:
                    for i in range(8):
                        total += _popcount(a_masks[ba, i] & b_masks[bb, i])
                elif ba >= 0:
                    total += a_counts[ba]
                elif bb >= 0:
                    total += b_counts[bb]
                continue
            for c in range(8):
                cx, cy, cz = ot.child_coords(x, y, z, c)
                ca = _child_state(a_nd_f, a_nd_u, a_nd_i, a_dense, a_linfo, a_hkeys, a_hvals, a_meta, a_mode,
                                  a_thr, sa, lv, cx, cy, cz, c)
                if ca == _NONE:
                    continue
                cb = _child_state(b_nd_f, b_nd_u, b_nd_i, b_dense, b_linfo, b_hkeys, b_hvals, b_meta, b_mode,
                                  b_thr, sb, lv, cx, cy, cz, c)
                if cb == _NONE:
                    continue
                stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = lv - 1, cx, cy, cz
                stack[top, 4], stack[top, 5] = ca, cb
                top += 1
        out[q] = total


def _map_args(tree: Octree, masks: BlockMasks) -> tuple:
    return (tree.nd_f, tree.nd_u, tree.nd_i, tree.dense, tree.linfo, tree.hkeys, tree.hvals, tree.meta,
            masks.masks, masks.counts, masks.mode, masks.threshold)


def count_tiles(tree: Octree, mode: int, threshold: float, tiles: np.ndarray,
                other: Octree | None = None, other_mode: int = BELOW, other_threshold: float = 0.0) -> np.ndarray:
    """Voxels of each tile (ids, see :class:`~pdcmap.mapping.octree.Changes`) that satisfy
    the predicate in ``tree`` (and, given ``other``, the other predicate in ``other``)."""
    tiles = np.ascontiguousarray(tiles, np.int64)
    out = np.zeros(tiles.shape[0], np.int64)
    if tiles.shape[0] == 0:
        return out
    a = _map_args(tree, block_masks(tree, mode, threshold))
    if other is None:
        b, single = a, True
    else:
        b, single = _map_args(other, block_masks(other, other_mode, other_threshold)), False
    _count_cubes(*a, *b, single, tiles, out)
    return out


# ------------------------------------------------------------------ counters

class _TileCounter:
    """Per-tile counts and their total, recounted where the maps changed."""

    def __init__(self, trees: tuple[Octree, ...]):
        self.trees = trees
        self.tile_counts = np.zeros(trees[0].tile_stamp.shape[0], np.int64)
        self.total = 0
        self.seen = [-1] * len(trees)

    def _count(self, tiles: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def voxels(self) -> int:
        """The count now: recounts the tiles changed since the last call."""
        stamps = [t.change_stamp for t in self.trees]
        if stamps == self.seen:
            return self.total
        changed = self.trees[0].tile_stamp > self.seen[0]
        for tree, seen in zip(self.trees[1:], self.seen[1:]):
            changed |= tree.tile_stamp > seen
        tiles = np.flatnonzero(changed)
        new = self._count(tiles)
        self.total += int(new.sum()) - int(self.tile_counts[tiles].sum())
        self.tile_counts[tiles] = new
        self.seen = stamps
        return self.total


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
        super().__init__((tree,))
        self.mode = int(mode)
        self.threshold = float(threshold)

    def _count(self, tiles: np.ndarray) -> np.ndarray:
        return count_tiles(self.trees[0], self.mode, self.threshold, tiles)


class OverlapCounter(_TileCounter):
    """Finest voxels satisfying (mode_a, threshold_a) in one octree and (mode_b,
    threshold_b) in another of the same size (e.g. free in both maps).

    Raises
    ------
    ValueError
        If the octrees differ in size.
    """

    def __init__(self, tree_a: Octree, mode_a: int, threshold_a: float, tree_b: Octree, mode_b: int,
                 threshold_b: float):
        if tree_a.size_voxels != tree_b.size_voxels:
            raise ValueError(f"maps of {tree_a.size_voxels} and {tree_b.size_voxels} voxels cannot be overlaid")
        super().__init__((tree_a, tree_b))
        self.a = (int(mode_a), float(threshold_a))
        self.b = (int(mode_b), float(threshold_b))

    def _count(self, tiles: np.ndarray) -> np.ndarray:
        return count_tiles(self.trees[0], *self.a, tiles, self.trees[1], *self.b)


def free_overlap(map_a, threshold_a: float, map_b, threshold_b: float) -> OverlapCounter:
    """An :class:`OverlapCounter` of the voxels free in both of two
    :class:`~pdcmap.mapping.OccupancyMap` s: observed with o < ``threshold_a`` in
    ``map_a`` and with o < ``threshold_b`` in ``map_b`` (log-odds).

    The maps must share their grid (voxel size and origin); only their sizes are
    checked here.
    """
    return OverlapCounter(map_a._tree, BELOW, threshold_a, map_b._tree, BELOW, threshold_b)
