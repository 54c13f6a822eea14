"""Storage of the multi-resolution occupancy map (DESIGN.md §3.4, §3.8).

The map is an octree over a cube of N = 2^K voxels. Level j holds cells of 2^j voxels:

- **Nodes** exist at levels 3..K (level 3 = one 8^3-voxel block, level K = the root,
  which always exists). A node holds one value (o = L w, w) that stands for the part of
  its cube not covered by existing children ("own region"), the children mask
  (levels >= 4) and summaries of its whole cube: max and min of o (unobserved space
  holding o = 0, so the max is conservative for planners) and whether any part is
  unobserved. A level-3 node may carry a **block**.
- **Blocks** hold 8^3 voxels at one of scales 0..3: (8 >> s)^3 cells of 2^s voxels,
  stored in the first (8 >> s)^3 entries of a 512-entry row, so a scale change needs no
  reallocation. Cell (i, j, k) of a scale-s block is entry (i n + j) n + k, n = 8 >> s.

A point's value is that of the finest existing node containing it (or of its block).
A newly created node or block inherits the value of the finest node above it, so
creating structure never changes the map. Cells store o = L w and the count w (uint8);
w = 0 means unobserved, and then o = 0.

With a free-space-only cap K > 0 (``SensorConfig.free_only_cap``, kept in ``meta``),
every cell and node value also keeps a **free-only count**: how many updates it took
from free-space-only pixels (at most K; :data:`FO_CLOSED` once the sensor has given it
occupied evidence, see :mod:`~pdcmap.mapping.integrator`). A cell's count is 4 bits,
two cells to a byte (:func:`cell_count`, :func:`set_cell_count`: half a byte per cell
rather than one is 8 % of a block), a node's a byte. New nodes and blocks inherit it
with the value, a coarsened cell takes the maximum of its children, a pruned node the
maximum over what it replaces. With K = 0 the counts are never written (their pages are
never committed) nor saved. Map files keep one byte per cell count, with
:data:`FO_CLOSED_SAVED` for closed (:meth:`Octree.export`, :meth:`Octree.from_export`).

Everything lives in flat NumPy arrays, handed to the numba kernels as one
:class:`OctreeArrays` (the :class:`Nodes`, the :class:`Blocks`, the :class:`Index`, the
counters ``meta``, the change stamps :class:`Changes` and the cells' free-only counts;
see :meth:`Octree.arrays`). Nodes are found through a per-level index, dense for levels
of at most 128^3 cells (8 MB for the block level of a 1024^3 map), an open-addressing
hash of (level, x, y, z) above that. Pools grow by doubling (``np.zeros`` pages are only
committed when first written); freed nodes and blocks are reused.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pdcmap._numba import njit
from pdcmap.mapping.io import RowChunks

BLOCK_LEVEL = 3
BLOCK_CELLS = 512

# Column indices of the node arrays.
ND_O, ND_MAX, ND_MIN = 0, 1, 2  # nd_f (float32)
ND_W, ND_UNOBS, ND_MASK, ND_FO = 0, 1, 2, 3  # nd_u (uint8)
ND_LEVEL, ND_X, ND_Y, ND_Z, ND_BLOCK = 0, 1, 2, 3, 4  # nd_i (int32); level -1 = free slot
# Column indices of the block arrays.
BK_MAX, BK_MIN = 0, 1  # bk_f (float32)
BK_X, BK_Y, BK_Z, BK_SCALE, BK_NODE, BK_UNOBS = 0, 1, 2, 3, 4, 5  # bk_i (int32); node -1 = free
# Entries of the meta array (int64).
M_N, M_K, M_NODES_HW, M_NODES_FREE, M_BLOCKS_HW, M_BLOCKS_FREE, M_HASH_LIVE, M_HASH_TOMB = range(8)
M_NODES_LIVE, M_BLOCKS_LIVE = 8, 9
# The change stamp (incremented by every integration) and the tile level (see Changes).
M_STAMP, M_TILE_LEVEL = 10, 11
# The free-space-only cap K (0: off, counts unused).
M_FO_CAP = 12
META_SIZE = 16

#: Free-only count of a cell the sensor has seen occupied: no free-only update ever again.
FO_CLOSED = 15
#: Largest free-space-only cap (below FO_CLOSED; a cell's count is 4 bits).
FO_CAP_MAX = 14
#: FO_CLOSED as map files store it (one byte per count, as before the counts were packed).
FO_CLOSED_SAVED = 255
#: Bytes of a block's row of packed free-only counts (two cells a byte).
BLOCK_COUNT_BYTES = BLOCK_CELLS // 2

#: Level of the change tiles: aligned cubes of 2^TILE_LEVEL voxels (16, 2^3 blocks).
TILE_LEVEL = 4

DENSE_MAX_CELLS = 128 ** 3
HASH_EMPTY = -1
HASH_TOMB = -2


# ------------------------------------------------------------------ the arrays

class Nodes(NamedTuple):
    """The node pool: row ``nid`` is one node.

    Attributes
    ----------
    f : (n, 3) float32
        Columns ``ND_O`` (the own region's o), ``ND_MAX``, ``ND_MIN`` (max and min o
        over the node's whole cube).
    u : (n, 4) uint8
        Columns ``ND_W`` (the own region's w), ``ND_UNOBS`` (any part of the cube
        unobserved), ``ND_MASK`` (bit c: child octant c exists), ``ND_FO`` (the own
        region's free-only count; 0 unless the cap is on).
    i : (n, 5) int32
        Columns ``ND_LEVEL`` (-1: free slot), ``ND_X``, ``ND_Y``, ``ND_Z`` (in cells of
        the node's level), ``ND_BLOCK`` (block id, -1: none).
    free : (n,) int32
        Released slots; the first ``meta[M_NODES_FREE]`` entries are valid.
    """

    f: np.ndarray
    u: np.ndarray
    i: np.ndarray
    free: np.ndarray


class Blocks(NamedTuple):
    """The block pool: row ``bid`` is one block of 8^3 voxels.

    Attributes
    ----------
    o, w : (b, 512) float32, uint8
        o = L w and the count w of the block's cells (first (8 >> scale)^3 entries).
    f : (b, 2) float32
        Columns ``BK_MAX``, ``BK_MIN``: max and min o over the block.
    i : (b, 6) int32
        Columns ``BK_X``, ``BK_Y``, ``BK_Z`` (block coordinates), ``BK_SCALE`` (0..3),
        ``BK_NODE`` (its level-3 node, -1: free slot), ``BK_UNOBS`` (any cell unobserved).
    free : (b,) int32
        Released slots; the first ``meta[M_BLOCKS_FREE]`` entries are valid.
    """

    o: np.ndarray
    w: np.ndarray
    f: np.ndarray
    i: np.ndarray
    free: np.ndarray


class Index(NamedTuple):
    """Node ids by (level, x, y, z).

    Attributes
    ----------
    dense : (d,) int32
        Node ids of the densely indexed levels (-1: none).
    linfo : (K + 1, 2) int64
        Per level: offset into ``dense`` (-1: the level is hashed) and side in cells.
    hkeys, hvals : (h,) int64, int32
        Open-addressing hash of the other levels: keys (``HASH_EMPTY``, ``HASH_TOMB``)
        and node ids; h is a power of two.
    """

    dense: np.ndarray
    linfo: np.ndarray
    hkeys: np.ndarray
    hvals: np.ndarray


class Changes(NamedTuple):
    """Where the map changed, by change stamp (derived bookkeeping, never saved).

    Every integration first increments ``meta[M_STAMP]``, then writes that stamp into
    the *tiles* (aligned cubes of 2^t voxels, t = ``meta[M_TILE_LEVEL]``, S = 2^(K - t)
    a side; tile (x, y, z) is entry (x S + y) S + z) where it may change a value.

    It also keeps *watched predicates* up to date (:meth:`Octree.watch`): a predicate
    selects observed cells by o (mode ``BELOW``: o < threshold, ``ABOVE``: o > threshold).
    For each one, every block carries the bit mask of its finest voxels whose cell
    satisfies it (voxel (i, j, k) of the block is bit 8 j + k of word i) and their
    number, and the tiles where the answer of some voxel flipped carry the stamp of the
    flip. Incremental volumes (:mod:`~pdcmap.mapping.volumes`) recount only those tiles.

    Attributes
    ----------
    tiles : (S^3,) int32
        Stamp of the last change of any value in each tile.
    modes : (P,) int64 ; thresholds : (P,) float64
        The watched predicates.
    masks : (P, b, 8) uint64 ; counts : (P, b) int64
        Per predicate and block: the voxel bits and their number.
    flips : (P, S^3) int32
        Per predicate: stamp of the last flip in each tile.
    """

    tiles: np.ndarray
    modes: np.ndarray
    thresholds: np.ndarray
    masks: np.ndarray
    counts: np.ndarray
    flips: np.ndarray


class OctreeArrays(NamedTuple):
    """All arrays of one octree, as the compiled kernels take them.

    ``meta`` (``META_SIZE`` int64) holds the cube (``M_N`` voxels, ``M_K`` levels),
    the pools' and hash's counters, the change stamp and the free-only cap (the other
    ``M_*`` entries). ``block_counts`` (b, 256) uint8 are the free-only counts of the
    block cells, two to a byte (:func:`cell_count`; cells numbered as in ``Blocks.o``;
    only written when the cap is on).
    """

    nodes: Nodes
    blocks: Blocks
    index: Index
    meta: np.ndarray
    changes: Changes
    block_counts: np.ndarray


# ------------------------------------------------------------------ the index
#
# Kernels (the compiled functions called from Python) take an OctreeArrays and unpack
# the parts they use once, at their top:
#
#   nd_f, nd_u, nd_i, nd_free = tree.nodes
#   bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
#   dense, linfo, hkeys, hvals = tree.index
#   meta = tree.meta
#
# The compiled helpers below take those arrays explicitly, in that order, never a
# tuple: taking an array out of a tuple inside a loop costs numba a reference-count
# round trip per iteration (hundreds of ns).

@njit(cache=True, nogil=True, inline="always")
def _hash_slot(key, mask):
    h = np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)
    h = h ^ (h >> np.uint64(31))
    return np.int64(h & np.uint64(mask))


@njit(cache=True, nogil=True, inline="always")
def _key(level, x, y, z, n):
    return ((np.int64(level) * n + x) * n + y) * n + z


@njit(cache=True, nogil=True, inline="always")
def _hash_find(hkeys, key):
    """Slot of ``key`` in the open-addressing table ``hkeys``, or -1 if absent."""
    mask = hkeys.shape[0] - 1
    h = _hash_slot(key, mask)
    while True:
        k = hkeys[h]
        if k == key:
            return h
        if k == HASH_EMPTY:
            return -1
        h = (h + 1) & mask


@njit(cache=True, nogil=True, inline="always")
def find_node(dense, linfo, hkeys, hvals, meta, level, x, y, z):
    """Node id at (level, x, y, z) in level-cell coordinates, or -1."""
    off = linfo[level, 0]
    side = linfo[level, 1]
    if off >= 0:
        return dense[off + (np.int64(x) * side + y) * side + z]
    h = _hash_find(hkeys, _key(level, x, y, z, meta[M_N]))
    if h < 0:
        return np.int32(-1)
    return hvals[h]


@njit(cache=True, nogil=True, inline="always")
def index_insert(dense, linfo, hkeys, hvals, meta, level, x, y, z, value):
    """Set the node id at (level, x, y, z) (the hash must have room: see reserve)."""
    off = linfo[level, 0]
    side = linfo[level, 1]
    if off >= 0:
        dense[off + (np.int64(x) * side + y) * side + z] = value
        return
    mask = hkeys.shape[0] - 1
    key = _key(level, x, y, z, meta[M_N])
    h = _hash_slot(key, mask)
    tomb = -1
    while True:
        k = hkeys[h]
        if k == key:
            hvals[h] = value
            return
        if k == HASH_TOMB and tomb < 0:
            tomb = h
        if k == HASH_EMPTY:
            break
        h = (h + 1) & mask
    if tomb >= 0:
        h = tomb
        meta[M_HASH_TOMB] -= 1
    hkeys[h] = key
    hvals[h] = value
    meta[M_HASH_LIVE] += 1


@njit(cache=True, nogil=True, inline="always")
def index_remove(dense, linfo, hkeys, hvals, meta, level, x, y, z):
    """Remove (level, x, y, z) from the index."""
    off = linfo[level, 0]
    side = linfo[level, 1]
    if off >= 0:
        dense[off + (np.int64(x) * side + y) * side + z] = -1
        return
    h = _hash_find(hkeys, _key(level, x, y, z, meta[M_N]))
    if h >= 0:
        hkeys[h] = HASH_TOMB
        meta[M_HASH_LIVE] -= 1
        meta[M_HASH_TOMB] += 1


@njit(cache=True, nogil=True)
def _rehash(old_keys, old_vals, new_keys, new_vals):
    mask = new_keys.shape[0] - 1
    live = 0
    for i in range(old_keys.shape[0]):
        key = old_keys[i]
        if key < 0:
            continue
        h = _hash_slot(key, mask)
        while new_keys[h] != HASH_EMPTY:
            h = (h + 1) & mask
        new_keys[h] = key
        new_vals[h] = old_vals[i]
        live += 1
    return live


# ------------------------------------------------------------------ pools

@njit(cache=True, nogil=True, inline="always")
def child_coords(x, y, z, c):
    """Coordinates of child octant ``c`` (bit 2 = x, bit 1 = y, bit 0 = z) one level down."""
    return 2 * x + ((c >> 2) & 1), 2 * y + ((c >> 1) & 1), 2 * z + (c & 1)


@njit(cache=True, nogil=True, inline="always")
def child_index(x, y, z):
    """Octant index of a cell within its parent."""
    return ((x & 1) << 2) | ((y & 1) << 1) | (z & 1)


@njit(cache=True, nogil=True)
def mark_changed(tiles, meta, level, x, y, z):
    """Stamp the tiles (a row of :class:`Changes` ``tiles`` or ``flips``) covering the
    cube (level, x, y, z) with the current change stamp."""
    t = meta[M_TILE_LEVEL]
    side = np.int64(1) << (meta[M_K] - t)
    stamp = np.int32(meta[M_STAMP])
    if level >= t:
        e = np.int64(1) << (level - t)
        x0, y0, z0 = np.int64(x) * e, np.int64(y) * e, np.int64(z) * e
        for a in range(x0, x0 + e):
            for b in range(y0, y0 + e):
                row = (a * side + b) * side
                for c in range(z0, z0 + e):
                    tiles[row + c] = stamp
    else:
        sh = t - level
        tiles[((np.int64(x) >> sh) * side + (np.int64(y) >> sh)) * side + (np.int64(z) >> sh)] = stamp


# ------------------------------------------------------------------ watched predicates

BELOW, ABOVE = 0, 1


@njit(cache=True, nogil=True, inline="always")
def hit(o, w, mode, threshold):
    """Whether a cell (o, w) satisfies the predicate (mode, threshold): observed, and
    o < threshold (``BELOW``) or o > threshold (``ABOVE``)."""
    if w == 0:
        return False
    return o < threshold if mode == BELOW else o > threshold


@njit(cache=True, nogil=True, inline="always")
def popcount(x):
    """Number of bits set in a uint64."""
    x = x - ((x >> np.uint64(1)) & np.uint64(0x5555555555555555))
    x = (x & np.uint64(0x3333333333333333)) + ((x >> np.uint64(2)) & np.uint64(0x3333333333333333))
    x = (x + (x >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return np.int64((x * np.uint64(0x0101010101010101)) >> np.uint64(56))


@njit(cache=True, nogil=True, inline="always")
def watch_block(bk_o, bk_w, bk_i, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips, meta, b, flip):
    """Recompute block ``b``'s masks and counts of every watched predicate.

    With ``flip``, the block's tile is stamped in ``ch_flips`` of each predicate whose
    mask changed (without, the block is new and holds its node's value: nothing flips).
    """
    s = bk_i[b, BK_SCALE]
    n = 8 >> s
    for p in range(ch_modes.shape[0]):
        mode, thr = ch_modes[p], ch_thr[p]
        changed = False
        count = np.int64(0)
        for i in range(8):
            base_a = (i >> s) * n
            word = np.uint64(0)
            for j in range(8):
                base = (base_a + (j >> s)) * n
                for k in range(8):
                    c = base + (k >> s)
                    if hit(bk_o[b, c], bk_w[b, c], mode, thr):
                        word |= np.uint64(1) << np.uint64(8 * j + k)
            if word != ch_masks[p, b, i]:
                changed = True
                ch_masks[p, b, i] = word
            count += popcount(word)
        ch_counts[p, b] = count
        if changed and flip:
            mark_changed(ch_flips[p], meta, BLOCK_LEVEL, bk_i[b, BK_X], bk_i[b, BK_Y], bk_i[b, BK_Z])


@njit(cache=True, nogil=True)
def watch_node_value(ch_modes, ch_thr, ch_flips, meta, level, x, y, z, mask, o_old, w_old, o_new, w_new):
    """Stamp the flips of a node's own-region value change (o_old, w_old) -> (o_new, w_new).

    The own region is the node's cube less its children (``mask``).
    """
    for p in range(ch_modes.shape[0]):
        if hit(o_old, w_old, ch_modes[p], ch_thr[p]) == hit(o_new, w_new, ch_modes[p], ch_thr[p]):
            continue
        if mask == 0:
            mark_changed(ch_flips[p], meta, level, x, y, z)
            continue
        for c in range(8):
            if not mask & (1 << c):
                cx, cy, cz = child_coords(x, y, z, c)
                mark_changed(ch_flips[p], meta, level - 1, cx, cy, cz)


@njit(cache=True, nogil=True)
def watch_prune(ch_modes, ch_thr, ch_flips, meta, level, x, y, z, mx):
    """Stamp the flips of pruning a node (every voxel of its fully observed cube takes
    o = ``mx``, its summary max): only where some voxel below ``mx`` may flip."""
    for p in range(ch_modes.shape[0]):
        if (ch_modes[p] == BELOW and mx >= ch_thr[p]) or (ch_modes[p] == ABOVE and mx > ch_thr[p]):
            mark_changed(ch_flips[p], meta, level, x, y, z)


@njit(cache=True, nogil=True)
def _watch_all_blocks(bk_o, bk_w, bk_i, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips, meta):
    for b in range(meta[M_BLOCKS_HW]):
        if bk_i[b, BK_NODE] >= 0:
            watch_block(bk_o, bk_w, bk_i, ch_modes, ch_thr, ch_masks, ch_counts, ch_flips, meta, b, False)


@njit(cache=True, nogil=True, inline="always")
def _pool_take(free_list, meta, m_free, m_hw, m_live):
    """A slot of a pool (nodes or blocks): the last freed one, else the next unused one.

    ``m_free``, ``m_hw`` and ``m_live`` are the pool's entries of ``meta``: the length
    of ``free_list``, the high-water mark and the live count.
    """
    if meta[m_free] > 0:
        meta[m_free] -= 1
        slot = free_list[meta[m_free]]
    else:
        slot = meta[m_hw]
        meta[m_hw] += 1
    meta[m_live] += 1
    return slot


@njit(cache=True, nogil=True, inline="always")
def _pool_put(free_list, meta, m_free, m_live, slot):
    """Return ``slot`` to its pool's free list (see :func:`_pool_take`)."""
    free_list[meta[m_free]] = slot
    meta[m_free] += 1
    meta[m_live] -= 1


@njit(cache=True, nogil=True, inline="always")
def new_node(nd_f, nd_u, nd_i, nd_free, meta, level, x, y, z, o, w):
    """A new node (not yet indexed) with value (o, w) and a uniform summary."""
    nid = _pool_take(nd_free, meta, M_NODES_FREE, M_NODES_HW, M_NODES_LIVE)
    nd_f[nid, ND_O] = o
    nd_u[nid, ND_W] = w
    nd_u[nid, ND_MASK] = 0
    nd_u[nid, ND_FO] = 0
    nd_f[nid, ND_MAX] = o  # unobserved space holds o = 0
    nd_f[nid, ND_MIN] = o
    nd_u[nid, ND_UNOBS] = w == 0
    nd_i[nid, ND_LEVEL] = level
    nd_i[nid, ND_X] = x
    nd_i[nid, ND_Y] = y
    nd_i[nid, ND_Z] = z
    nd_i[nid, ND_BLOCK] = -1
    return nid


@njit(cache=True, nogil=True, inline="always")
def release_node(nd_i, nd_free, meta, nid):
    """Return a node slot to the free list (the caller removes it from the index)."""
    nd_i[nid, ND_LEVEL] = -1
    nd_i[nid, ND_BLOCK] = -1
    _pool_put(nd_free, meta, M_NODES_FREE, M_NODES_LIVE, nid)


@njit(cache=True, nogil=True, inline="always")
def new_block(bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, nd_i, meta, nid, scale, o, w, count):
    """A new block for level-3 node ``nid``, every cell set to (o, w) and free-only
    count ``count`` (written only when the cap is on)."""
    bid = _pool_take(bk_free, meta, M_BLOCKS_FREE, M_BLOCKS_HW, M_BLOCKS_LIVE)
    n = 8 >> scale
    m = n * n * n
    for c in range(m):
        bk_o[bid, c] = o
        bk_w[bid, c] = w
    for c in range(m, BLOCK_CELLS):
        bk_o[bid, c] = 0.0
        bk_w[bid, c] = 0
    if meta[M_FO_CAP] > 0:
        for k in range(BLOCK_COUNT_BYTES):
            lo = count if 2 * k < m else 0
            hi = count if 2 * k + 1 < m else 0
            bk_c[bid, k] = lo | (hi << 4)
    bk_i[bid, BK_X] = nd_i[nid, ND_X]
    bk_i[bid, BK_Y] = nd_i[nid, ND_Y]
    bk_i[bid, BK_Z] = nd_i[nid, ND_Z]
    bk_i[bid, BK_SCALE] = scale
    bk_i[bid, BK_NODE] = nid
    bk_f[bid, BK_MAX] = o
    bk_f[bid, BK_MIN] = o
    bk_i[bid, BK_UNOBS] = w == 0
    nd_i[nid, ND_BLOCK] = bid
    return bid


@njit(cache=True, nogil=True, inline="always")
def release_block(bk_i, bk_free, nd_i, meta, bid):
    """Detach block ``bid`` from its node and return it to the free list."""
    nid = bk_i[bid, BK_NODE]
    if nid >= 0:
        nd_i[nid, ND_BLOCK] = -1
    bk_i[bid, BK_NODE] = -1
    _pool_put(bk_free, meta, M_BLOCKS_FREE, M_BLOCKS_LIVE, bid)


# ------------------------------------------------------------------ structure

@njit(cache=True, nogil=True)
def make_node(nd_f, nd_u, nd_i, nd_free, dense, linfo, hkeys, hvals, meta, level, x, y, z):
    """Create the missing node at (level, x, y, z) and its missing ancestors.

    New nodes inherit the value of the finest existing ancestor. (The slow path of
    :func:`find_or_make_node`; kept out of line so that loops stay light.)
    """
    top = meta[M_K]
    a = level + 1
    pid = np.int32(-1)
    while a <= top:
        sh = a - level
        pid = find_node(dense, linfo, hkeys, hvals, meta, a, x >> sh, y >> sh, z >> sh)
        if pid >= 0:
            break
        a += 1
    o = nd_f[pid, ND_O]
    w = nd_u[pid, ND_W]
    count = nd_u[pid, ND_FO]
    for lv in range(a - 1, level - 1, -1):
        sh = lv - level
        cx, cy, cz = x >> sh, y >> sh, z >> sh
        cid = new_node(nd_f, nd_u, nd_i, nd_free, meta, lv, cx, cy, cz, o, w)
        nd_u[cid, ND_FO] = count
        index_insert(dense, linfo, hkeys, hvals, meta, lv, cx, cy, cz, cid)
        nd_u[pid, ND_MASK] |= np.uint8(1 << child_index(cx, cy, cz))
        pid = cid
    return pid


@njit(cache=True, nogil=True, inline="always")
def find_or_make_node(nd_f, nd_u, nd_i, nd_free, dense, linfo, hkeys, hvals, meta, level, x, y, z):
    """Id of the node at (level, x, y, z), created (with missing ancestors) if needed."""
    nid = find_node(dense, linfo, hkeys, hvals, meta, level, x, y, z)
    if nid >= 0:
        return np.int64(nid)
    return np.int64(make_node(nd_f, nd_u, nd_i, nd_free, dense, linfo, hkeys, hvals, meta, level, x, y, z))


@njit(cache=True, nogil=True)
def find_or_make_block(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys,
                       hvals, meta, bx, by, bz, scale):
    """Block id at block coordinates (bx, by, bz), creating node and block if needed.

    Returns (block id, created).
    """
    nid = find_or_make_node(nd_f, nd_u, nd_i, nd_free, dense, linfo, hkeys, hvals, meta,
                            BLOCK_LEVEL, bx, by, bz)
    bid = nd_i[nid, ND_BLOCK]
    if bid >= 0:
        return np.int64(bid), False
    bid = new_block(bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, nd_i, meta, nid, scale, nd_f[nid, ND_O],
                    nd_u[nid, ND_W], nd_u[nid, ND_FO])
    return np.int64(bid), True


@njit(cache=True, nogil=True, inline="always")
def block_summary(bk_o, bk_w, bk_f, bk_i, bid):
    """Recompute a block's summary: max / min of o over its cells, any unobserved.

    Unobserved cells hold o = 0 (an invariant of every writer), so they count as 0
    and the loops are plain, vectorisable reductions.
    """
    n = 8 >> bk_i[bid, BK_SCALE]
    m = n * n * n
    mx = np.float32(-3e38)
    mn = np.float32(3e38)
    for c in range(m):
        v = bk_o[bid, c]
        mx = v if v > mx else mx
        mn = v if v < mn else mn
    w_lo = np.uint8(255)
    for c in range(m):
        w_lo = min(w_lo, bk_w[bid, c])
    bk_f[bid, BK_MAX] = mx
    bk_f[bid, BK_MIN] = mn
    bk_i[bid, BK_UNOBS] = w_lo == 0


@njit(cache=True, nogil=True)
def remove_subtree(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals,
                   meta, nid, stack):
    """Remove node ``nid``, all its descendants and their blocks from the map.

    The caller clears the parent's mask bit. ``stack`` is int32 scratch of node capacity.
    Returns the largest free-only count removed (0 when the cap is off).
    """
    counted = meta[M_FO_CAP] > 0
    count = np.uint8(0)
    top = 0
    stack[top] = nid
    top += 1
    while top > 0:
        top -= 1
        n = stack[top]
        lv = nd_i[n, ND_LEVEL]
        x, y, z = nd_i[n, ND_X], nd_i[n, ND_Y], nd_i[n, ND_Z]
        if counted:
            count = max(count, nd_u[n, ND_FO])
        if lv == BLOCK_LEVEL:
            if nd_i[n, ND_BLOCK] >= 0:
                if counted:
                    count = max(count, block_count_range(bk_c, bk_i, nd_i[n, ND_BLOCK])[1])
                release_block(bk_i, bk_free, nd_i, meta, nd_i[n, ND_BLOCK])
        else:
            mask = nd_u[n, ND_MASK]
            for c in range(8):
                if mask & (1 << c):
                    cx, cy, cz = child_coords(x, y, z, c)
                    cid = find_node(dense, linfo, hkeys, hvals, meta, lv - 1, cx, cy, cz)
                    if cid >= 0:
                        stack[top] = cid
                        top += 1
        index_remove(dense, linfo, hkeys, hvals, meta, lv, x, y, z)
        release_node(nd_i, nd_free, meta, n)
    return count


@njit(cache=True, nogil=True, inline="always")
def cell_count(bk_c, bid, c):
    """Free-only count of cell ``c`` of block ``bid`` (4 bits: cell 2k is the low half of
    byte k, cell 2k + 1 the high half)."""
    return np.uint8((bk_c[bid, c >> 1] >> ((c & 1) << 2)) & 15)


@njit(cache=True, nogil=True, inline="always")
def set_cell_count(bk_c, bid, c, count):
    """Set the free-only count of cell ``c`` of block ``bid`` (0..15), keeping its pair's."""
    shift = (c & 1) << 2
    bk_c[bid, c >> 1] = np.uint8((bk_c[bid, c >> 1] & (240 >> shift)) | (count << shift))


@njit(cache=True, nogil=True, inline="always")
def block_count_range(bk_c, bk_i, bid):
    """The smallest and the largest free-only count of block ``bid``'s cells."""
    n = 8 >> bk_i[bid, BK_SCALE]
    lo = np.uint8(255)
    hi = np.uint8(0)
    for c in range(n * n * n):
        v = cell_count(bk_c, bid, c)
        lo = min(lo, v)
        hi = max(hi, v)
    return lo, hi


@njit(cache=True, nogil=True)
def prune_node(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals, meta,
               nid, w_max, stack):
    """Drop the children (or block) of ``nid``; it keeps the single value (max o, w_max)
    and the largest free-only count of what it replaces.

    Out of line on purpose: it is rare, and keeping it out of the callers' loops keeps
    those loops light.
    """
    mx = nd_f[nid, ND_MAX]
    lv = nd_i[nid, ND_LEVEL]
    count = nd_u[nid, ND_FO]
    if lv == BLOCK_LEVEL:
        if nd_i[nid, ND_BLOCK] >= 0:
            if meta[M_FO_CAP] > 0:
                count = max(count, block_count_range(bk_c, bk_i, nd_i[nid, ND_BLOCK])[1])
            release_block(bk_i, bk_free, nd_i, meta, nd_i[nid, ND_BLOCK])
    else:
        mask = nd_u[nid, ND_MASK]
        x, y, z = nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z]
        for c in range(8):
            if mask & (1 << c):
                cx, cy, cz = child_coords(x, y, z, c)
                cid = find_node(dense, linfo, hkeys, hvals, meta, lv - 1, cx, cy, cz)
                count = max(count, remove_subtree(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free,
                                                  bk_c, dense, linfo, hkeys, hvals, meta, cid, stack))
        nd_u[nid, ND_MASK] = 0
    nd_f[nid, ND_O] = mx
    nd_u[nid, ND_W] = w_max
    nd_u[nid, ND_FO] = count
    nd_f[nid, ND_MIN] = mx


@njit(cache=True, nogil=True, inline="always")
def summarise(nd_f, nd_u, nd_i, bk_f, bk_i, dense, linfo, hkeys, hvals, meta, nid, saturated):
    """Recompute a node's summary from its value, block and children.

    Summaries are the max and min of o over the node's whole cube (unobserved space
    counting as o = 0) and whether any of it is unobserved; children's summaries must
    be up to date. Returns whether the node should be pruned: it has children (or a
    block), is fully observed and its maximum o is at or below ``saturated``.
    """
    lv = nd_i[nid, ND_LEVEL]
    mx = -np.inf
    mn = np.inf
    unobs = 0
    has_parts = False
    if lv == BLOCK_LEVEL:
        bid = nd_i[nid, ND_BLOCK]
        if bid >= 0:
            has_parts = True
            mx = bk_f[bid, BK_MAX]
            mn = bk_f[bid, BK_MIN]
            unobs = bk_i[bid, BK_UNOBS]
        else:
            mx = nd_f[nid, ND_O]  # 0 where unobserved
            mn = mx
            unobs = nd_u[nid, ND_W] == 0
    else:
        mask = nd_u[nid, ND_MASK]
        if mask != 255:
            mx = nd_f[nid, ND_O]
            mn = mx
            unobs = nd_u[nid, ND_W] == 0
        if mask != 0:
            has_parts = True
            x, y, z = nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z]
            for c in range(8):
                if mask & (1 << c):
                    cx, cy, cz = child_coords(x, y, z, c)
                    cid = find_node(dense, linfo, hkeys, hvals, meta, lv - 1, cx, cy, cz)
                    if nd_u[cid, ND_UNOBS]:
                        unobs = 1
                    mx = max(mx, nd_f[cid, ND_MAX])
                    mn = min(mn, nd_f[cid, ND_MIN])
    nd_f[nid, ND_MAX] = mx
    nd_f[nid, ND_MIN] = mn
    nd_u[nid, ND_UNOBS] = unobs
    return has_parts and unobs == 0 and mx <= saturated


@njit(cache=True, nogil=True, inline="always")
def refresh(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals, meta,
            nid, saturated, w_max, stack):
    """:func:`summarise` then :func:`prune_node` if saturated free.

    A fully observed region whose maximum o is at or below ``saturated`` loses its
    children (or block) and keeps the single value (max o, w_max): conservative, no
    part of it becomes more free.
    """
    if summarise(nd_f, nd_u, nd_i, bk_f, bk_i, dense, linfo, hkeys, hvals, meta, nid, saturated):
        prune_node(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, bk_c, dense, linfo, hkeys, hvals,
                   meta, nid, w_max, stack)


@njit(cache=True, nogil=True, inline="always")
def voxel_slot(nd_i, bk_i, dense, linfo, hkeys, hvals, meta, vx, vy, vz):
    """Where finest voxel (vx, vy, vz) keeps its value: (block, cell, node).

    block >= 0: cell ``cell`` of that block; else node >= 0: that node's own value (the
    finest node holding the voxel); both -1: nothing holds it (unobserved).
    """
    nid = find_node(dense, linfo, hkeys, hvals, meta, BLOCK_LEVEL, vx >> 3, vy >> 3, vz >> 3)
    if nid >= 0:
        bid = nd_i[nid, ND_BLOCK]
        if bid >= 0:
            s = bk_i[bid, BK_SCALE]
            n = 8 >> s
            return bid, ((((vx & 7) >> s) * n) + ((vy & 7) >> s)) * n + ((vz & 7) >> s), nid
        return -1, 0, nid
    top = meta[M_K]
    for lv in range(BLOCK_LEVEL + 1, top + 1):
        nid = find_node(dense, linfo, hkeys, hvals, meta, lv, vx >> lv, vy >> lv, vz >> lv)
        if nid >= 0:
            return -1, 0, nid
    return -1, 0, -1


@njit(cache=True, nogil=True, inline="always")
def voxel_value(nd_f, nd_u, nd_i, bk_o, bk_w, bk_i, dense, linfo, hkeys, hvals, meta, vx, vy, vz):
    """(o, w) at finest voxel (vx, vy, vz) inside the cube (finest level holding data)."""
    bid, c, nid = voxel_slot(nd_i, bk_i, dense, linfo, hkeys, hvals, meta, vx, vy, vz)
    if bid >= 0:
        return bk_o[bid, c], bk_w[bid, c]
    if nid >= 0:
        return nd_f[nid, ND_O], nd_u[nid, ND_W]
    return np.float32(0.0), np.uint8(0)


@njit(cache=True, nogil=True, inline="always")
def voxel_value_count(nd_f, nd_u, nd_i, bk_o, bk_w, bk_i, bk_c, dense, linfo, hkeys, hvals, meta, vx, vy, vz):
    """(o, w, free-only count) at finest voxel (vx, vy, vz), as :func:`voxel_value`."""
    bid, c, nid = voxel_slot(nd_i, bk_i, dense, linfo, hkeys, hvals, meta, vx, vy, vz)
    if bid >= 0:
        return bk_o[bid, c], bk_w[bid, c], cell_count(bk_c, bid, c)
    if nid >= 0:
        return nd_f[nid, ND_O], nd_u[nid, ND_W], nd_u[nid, ND_FO]
    return np.float32(0.0), np.uint8(0), np.uint8(0)


@njit(cache=True, nogil=True)
def _add_root(tree):
    """Create and index the root (level K, unobserved) of an empty octree."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    k = meta[M_K]
    root = new_node(nd_f, nd_u, nd_i, nd_free, meta, k, 0, 0, 0, np.float32(0.0), np.uint8(0))
    index_insert(dense, linfo, hkeys, hvals, meta, k, 0, 0, 0, root)


@njit(cache=True, nogil=True)
def _rebuild_index(tree):
    """Re-insert every live node into a cleared index (after loading or growing)."""
    nd_i = tree.nodes.i
    dense, linfo, hkeys, hvals = tree.index
    meta = tree.meta
    for nid in range(meta[M_NODES_HW]):
        lv = nd_i[nid, ND_LEVEL]
        if lv >= 0:
            index_insert(dense, linfo, hkeys, hvals, meta, lv, nd_i[nid, ND_X], nd_i[nid, ND_Y], nd_i[nid, ND_Z], nid)


# ------------------------------------------------------------------ the container

def _level_table(k: int) -> tuple[np.ndarray, int]:
    """(linfo (k+1, 2) int64 of (dense offset or -1, side), total dense cells)."""
    linfo = np.full((k + 1, 2), -1, dtype=np.int64)
    off = 0
    for lv in range(BLOCK_LEVEL, k + 1):
        side = 1 << (k - lv)
        linfo[lv, 1] = side
        if side ** 3 <= DENSE_MAX_CELLS:
            linfo[lv, 0] = off
            off += side ** 3
    return linfo, off


class Octree:
    """Node and block pools plus the per-level index of one map.

    Parameters
    ----------
    size_voxels : int
        Edge of the cube in finest voxels (a power of two, >= 16).
    node_capacity, block_capacity : int
        Initial pool sizes (they grow as needed).
    free_only_cap : int
        Free-space-only updates a cell accepts (0: no limit, counts unused; at most
        :data:`FO_CAP_MAX`).
    """

    def __init__(self, size_voxels: int, node_capacity: int = 4096, block_capacity: int = 1024,
                 free_only_cap: int = 0):
        k = int(size_voxels).bit_length() - 1
        if size_voxels != (1 << k) or k < 4:
            raise ValueError(f"size_voxels must be a power of two >= 16, got {size_voxels}")
        if not 0 <= int(free_only_cap) <= FO_CAP_MAX:
            raise ValueError(f"free_only_cap must be in 0..{FO_CAP_MAX}, got {free_only_cap}")
        self.free_only_cap = int(free_only_cap)
        self.size_voxels = int(size_voxels)
        self.levels = k
        self.linfo, n_dense = _level_table(k)
        self.dense = np.full(n_dense, -1, dtype=np.int32)
        self.hashed = bool((self.linfo[BLOCK_LEVEL:, 0] < 0).any())
        hcap = 1 << 12 if self.hashed else 1
        self.hkeys = np.full(hcap, HASH_EMPTY, dtype=np.int64)
        self.hvals = np.full(hcap, -1, dtype=np.int32)
        self.meta = np.zeros(META_SIZE, dtype=np.int64)
        self.meta[M_N] = self.size_voxels
        self.meta[M_K] = k
        self.meta[M_FO_CAP] = self.free_only_cap
        # Tiles of 2^4 voxels (2^3 blocks), at most 128^3 of them.
        self.tile_level = min(k, max(TILE_LEVEL, k - 7))
        self.meta[M_TILE_LEVEL] = self.tile_level
        n_tiles = (1 << (k - self.tile_level)) ** 3
        self.tile_stamp = np.zeros(n_tiles, np.int32)
        self.watch_modes = np.zeros(0, np.int64)
        self.watch_thresholds = np.zeros(0, np.float64)
        self.watch_flips = np.zeros((0, n_tiles), np.int32)
        self.watch_masks = np.zeros((0, 0, 8), np.uint64)
        self.watch_counts = np.zeros((0, 0), np.int64)
        self._alloc_nodes(max(16, node_capacity))
        self._alloc_blocks(max(16, block_capacity))
        _add_root(self.arrays())

    # -- pools ---------------------------------------------------------------
    def _alloc_nodes(self, cap: int, old: "tuple | None" = None) -> None:
        nd_f = np.zeros((cap, 3), np.float32)
        nd_u = np.zeros((cap, 4), np.uint8)
        nd_i = np.full((cap, 5), -1, np.int32)
        nd_free = np.zeros(cap, np.int32)
        if old is not None:
            n = old[0].shape[0]
            nd_f[:n], nd_u[:n], nd_i[:n], nd_free[:n] = old
        self.nd_f, self.nd_u, self.nd_i, self.nd_free = nd_f, nd_u, nd_i, nd_free

    def _alloc_blocks(self, cap: int, old: "tuple | None" = None) -> None:
        bk_o = np.zeros((cap, BLOCK_CELLS), np.float32)
        bk_w = np.zeros((cap, BLOCK_CELLS), np.uint8)
        bk_f = np.zeros((cap, 2), np.float32)
        bk_i = np.full((cap, 6), -1, np.int32)
        bk_free = np.zeros(cap, np.int32)
        bk_c = np.zeros((cap, BLOCK_COUNT_BYTES), np.uint8)  # pages stay uncommitted with the cap off
        if old is not None:
            n = old[0].shape[0]
            bk_o[:n], bk_w[:n], bk_f[:n], bk_i[:n], bk_free[:n] = old[:5]
            if self.free_only_cap:
                bk_c[:n] = old[5]
        self.bk_o, self.bk_w, self.bk_f, self.bk_i, self.bk_free = bk_o, bk_w, bk_f, bk_i, bk_free
        self.bk_c = bk_c
        if hasattr(self, "watch_masks"):
            self._grow_watch(cap)

    def reserve(self, n_nodes: int, n_blocks: int) -> None:
        """Make room for ``n_nodes`` more nodes and ``n_blocks`` more blocks."""
        meta = self.meta
        need = int(meta[M_NODES_HW]) + max(0, n_nodes - int(meta[M_NODES_FREE]))
        cap = self.nd_f.shape[0]
        if need > cap:
            old = (self.nd_f, self.nd_u, self.nd_i, self.nd_free)
            self._alloc_nodes(max(need, 2 * cap), old)
        need = int(meta[M_BLOCKS_HW]) + max(0, n_blocks - int(meta[M_BLOCKS_FREE]))
        cap = self.bk_o.shape[0]
        if need > cap:
            old = (self.bk_o, self.bk_w, self.bk_f, self.bk_i, self.bk_free, self.bk_c)
            self.bk_o = self.bk_w = self.bk_c = None  # let the old pool go as early as possible
            self._alloc_blocks(max(need, 2 * cap), old)
            del old
        if self.hashed:
            used = int(meta[M_HASH_LIVE] + meta[M_HASH_TOMB]) + n_nodes
            if 2 * used > self.hkeys.shape[0]:
                live = int(meta[M_HASH_LIVE]) + n_nodes
                hcap = 1 << max(12, int(4 * live - 1).bit_length())
                keys = np.full(hcap, HASH_EMPTY, dtype=np.int64)
                vals = np.full(hcap, -1, dtype=np.int32)
                meta[M_HASH_LIVE] = _rehash(self.hkeys, self.hvals, keys, vals)
                meta[M_HASH_TOMB] = 0
                self.hkeys, self.hvals = keys, vals

    def arrays(self) -> OctreeArrays:
        """The arrays as the compiled functions take them.

        Valid until the next :meth:`reserve` (which may replace the pools).
        """
        return OctreeArrays(Nodes(self.nd_f, self.nd_u, self.nd_i, self.nd_free),
                            Blocks(self.bk_o, self.bk_w, self.bk_f, self.bk_i, self.bk_free),
                            Index(self.dense, self.linfo, self.hkeys, self.hvals), self.meta,
                            Changes(self.tile_stamp, self.watch_modes, self.watch_thresholds, self.watch_masks,
                                    self.watch_counts, self.watch_flips), self.bk_c)

    # -- changes ---------------------------------------------------------------
    @property
    def change_stamp(self) -> int:
        """The current change stamp (see :class:`Changes`)."""
        return int(self.meta[M_STAMP])

    def begin_change(self) -> int:
        """Start a new change (an integration): increment and return the stamp."""
        self.meta[M_STAMP] += 1
        return int(self.meta[M_STAMP])

    def changed_tiles(self, since: int) -> np.ndarray:
        """Ids of the tiles changed after stamp ``since`` (int64, ascending; all for -1)."""
        return np.flatnonzero(self.tile_stamp > since)

    def watch(self, mode: int, threshold: float) -> int:
        """Index of the watched predicate (mode, threshold), added if new (see :class:`Changes`).

        Adding one computes its masks for every block; from then on the integrator keeps
        them up to date (a cost of one pass over each block it changes).
        """
        mode, threshold = int(mode), float(threshold)
        if mode not in (BELOW, ABOVE):
            raise ValueError(f"predicate mode must be BELOW (0) or ABOVE (1), got {mode}")
        for p in range(self.watch_modes.shape[0]):
            if self.watch_modes[p] == mode and self.watch_thresholds[p] == threshold:
                return p
        cap = self.bk_o.shape[0]
        p = self.watch_modes.shape[0]
        self.watch_modes = np.append(self.watch_modes, mode)
        self.watch_thresholds = np.append(self.watch_thresholds, threshold)
        self.watch_flips = np.concatenate([self.watch_flips, np.zeros((1, self.tile_stamp.shape[0]), np.int32)])
        masks = np.zeros((p + 1, cap, 8), np.uint64)
        counts = np.zeros((p + 1, cap), np.int64)
        masks[:p], counts[:p] = self.watch_masks, self.watch_counts
        self.watch_masks, self.watch_counts = masks, counts
        one = slice(p, p + 1)
        _watch_all_blocks(self.bk_o, self.bk_w, self.bk_i, self.watch_modes[one], self.watch_thresholds[one],
                          self.watch_masks[one], self.watch_counts[one], self.watch_flips[one], self.meta)
        return p

    def _grow_watch(self, cap: int) -> None:
        p, n = self.watch_masks.shape[:2]
        if n >= cap:
            return
        masks = np.zeros((p, cap, 8), np.uint64)
        counts = np.zeros((p, cap), np.int64)
        masks[:, :n], counts[:, :n] = self.watch_masks, self.watch_counts
        self.watch_masks, self.watch_counts = masks, counts

    # -- inspection ------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        """Live nodes (the root included)."""
        return int(self.meta[M_NODES_LIVE])

    @property
    def n_blocks(self) -> int:
        """Live blocks."""
        return int(self.meta[M_BLOCKS_LIVE])

    def live_block_ids(self) -> np.ndarray:
        """Ids of live blocks, ascending, int64."""
        hw = int(self.meta[M_BLOCKS_HW])
        return np.flatnonzero(self.bk_i[:hw, BK_NODE] >= 0)

    def live_node_ids(self) -> np.ndarray:
        """Ids of live nodes, ascending, int64."""
        hw = int(self.meta[M_NODES_HW])
        return np.flatnonzero(self.nd_i[:hw, ND_LEVEL] >= 0)

    def nbytes(self, live: bool = False) -> int:
        """Bytes held by the pools and index (``live``: only live nodes and blocks)."""
        counts = (self.bk_c,) if self.free_only_cap else ()  # with the cap off never written
        if not live:
            nodes, blocks, index, meta, changes, _ = self.arrays()
            return sum(a.nbytes for a in (*nodes, *blocks, *index, meta, *changes, *counts))
        per_node = sum(a.itemsize * (a.size // a.shape[0]) for a in (self.nd_f, self.nd_u, self.nd_i, self.nd_free))
        per_block = sum(a.itemsize * (a.size // a.shape[0])
                        for a in (self.bk_o, self.bk_w, self.bk_f, self.bk_i, self.bk_free, *counts))
        per_block += self.watch_modes.shape[0] * (8 * 8 + 8)
        index = (self.dense.nbytes + self.hkeys.nbytes + self.hvals.nbytes + self.tile_stamp.nbytes
                 + self.watch_flips.nbytes)
        return self.n_nodes * per_node + self.n_blocks * per_block + index

    # -- compact export / import (exact round trip) ----------------------------------
    def export(self, band_blocks: int | None = None) -> dict[str, np.ndarray | RowChunks]:
        """Live nodes and blocks in a canonical order, with unused cells zeroed.

        Nodes are sorted by (level, x, y, z), blocks by their node's order, so two
        octrees holding the same map export identical arrays. With the free-only cap on,
        ``block_c`` holds the cells' free-only counts (node counts are in ``node_u``).
        With ``band_blocks``, the cell arrays ``block_o``, ``block_w`` (and ``block_c``)
        come as :class:`~pdcmap.mapping.io.RowChunks` of that many blocks per band (for
        saving a large map without copying all its cells at once); their bands are
        gathered from the pools when written, so the octree must not change before then.
        """
        nodes = self.live_node_ids()
        ni = self.nd_i[nodes]
        order = np.lexsort((ni[:, ND_Z], ni[:, ND_Y], ni[:, ND_X], ni[:, ND_LEVEL]))
        nodes = nodes[order]
        ni = self.nd_i[nodes].copy()
        node_block = ni[:, ND_BLOCK]
        has_block = node_block >= 0
        blocks = node_block[has_block].astype(np.int64)
        new_block_id = np.full(ni.shape[0], -1, np.int32)
        new_block_id[has_block] = np.arange(int(has_block.sum()), dtype=np.int32)
        bk_i = self.bk_i[blocks]
        bk_i[:, BK_NODE] = np.flatnonzero(has_block).astype(np.int32)
        ni[:, ND_BLOCK] = new_block_id
        scale = bk_i[:, BK_SCALE].copy()
        pools = {"block_o": self.bk_o, "block_w": self.bk_w}
        if self.free_only_cap:
            pools["block_c"] = self.bk_c
        if band_blocks is None:
            cells = {key: _block_cells(pool, blocks, scale, key == "block_c") for key, pool in pools.items()}
        else:
            cells = {key: _cell_bands(pool, blocks, scale, max(1, int(band_blocks)), key == "block_c")
                     for key, pool in pools.items()}
        node_u = self.nd_u[nodes]
        node_u[node_u[:, ND_FO] == FO_CLOSED, ND_FO] = FO_CLOSED_SAVED
        return {
            "node_f": self.nd_f[nodes],
            "node_u": node_u,
            "node_i": ni,
            **cells,
            "block_f": self.bk_f[blocks],
            "block_i": bk_i,
        }

    @classmethod
    def from_export(cls, size_voxels: int, d: dict[str, np.ndarray], free_only_cap: int = 0) -> "Octree":
        """Rebuild an octree from :meth:`export` arrays (validated).

        Arrays without free-only counts (an older map file: ``node_u`` of three
        columns, no ``block_c``) load with every count 0.
        """
        node_f = np.ascontiguousarray(d["node_f"], np.float32)
        node_u = np.ascontiguousarray(d["node_u"], np.uint8)
        node_i = np.ascontiguousarray(d["node_i"], np.int32)
        block_o = np.ascontiguousarray(d["block_o"], np.float32)
        block_w = np.ascontiguousarray(d["block_w"], np.uint8)
        block_f = np.ascontiguousarray(d["block_f"], np.float32)
        block_i = np.ascontiguousarray(d["block_i"], np.int32)
        nn, nb = node_f.shape[0], block_o.shape[0]
        if node_u.ndim == 2 and node_u.shape[1] == 3:
            node_u = np.concatenate([node_u, np.zeros((nn, 1), np.uint8)], axis=1)
        block_c = d.get("block_c")
        block_c = (np.zeros((nb, BLOCK_CELLS), np.uint8) if block_c is None
                   else np.ascontiguousarray(block_c, np.uint8))
        tree = cls(size_voxels, node_capacity=nn + 16, block_capacity=nb + 16, free_only_cap=free_only_cap)
        k = tree.levels
        if (node_f.shape != (nn, 3) or node_u.shape != (nn, 4) or node_i.shape != (nn, 5)
                or block_o.shape != (nb, BLOCK_CELLS) or block_w.shape != (nb, BLOCK_CELLS)
                or block_c.shape != (nb, BLOCK_CELLS) or block_f.shape != (nb, 2) or block_i.shape != (nb, 6)):
            raise ValueError("octree arrays have inconsistent shapes")
        if ((block_c > FO_CAP_MAX) & (block_c != FO_CLOSED_SAVED)).any() or (
                (node_u[:, ND_FO] > FO_CAP_MAX) & (node_u[:, ND_FO] != FO_CLOSED_SAVED)).any():
            raise ValueError(f"octree free-only counts above {FO_CAP_MAX}")
        lv = node_i[:, ND_LEVEL]
        if nn == 0 or lv.min() < BLOCK_LEVEL or lv.max() > k or int((lv == k).sum()) != 1:
            raise ValueError("octree nodes have invalid levels or no single root")
        side = (1 << (k - lv)).astype(np.int64)
        if (node_i[:, ND_X:ND_Z + 1] < 0).any() or (node_i[:, ND_X:ND_Z + 1] >= side[:, None]).any():
            raise ValueError("octree node coordinates outside the cube")
        nb_ref = node_i[:, ND_BLOCK]
        if nb_ref.max(initial=-1) >= nb or ((nb_ref >= 0) & (lv != BLOCK_LEVEL)).any():
            raise ValueError("octree node refers to a missing block")
        if nb and ((block_i[:, BK_NODE] < 0).any() or (block_i[:, BK_NODE] >= nn).any()
                   or (block_i[:, BK_SCALE] < 0).any() or (block_i[:, BK_SCALE] > 3).any()):
            raise ValueError("octree block has an invalid node or scale")
        # The root was created by __init__ as node 0; replace the whole pool.
        tree.dense[:] = -1
        tree.hkeys[:] = HASH_EMPTY
        tree.meta[M_HASH_LIVE] = 0
        tree.meta[M_HASH_TOMB] = 0
        tree.reserve(nn, nb)
        tree.nd_f[:nn], tree.nd_u[:nn], tree.nd_i[:nn] = node_f, node_u, node_i
        fo = tree.nd_u[:nn, ND_FO]
        fo[fo == FO_CLOSED_SAVED] = FO_CLOSED
        tree.nd_i[nn:] = -1
        tree.bk_o[:nb], tree.bk_w[:nb], tree.bk_f[:nb], tree.bk_i[:nb] = block_o, block_w, block_f, block_i
        if tree.free_only_cap:
            tree.bk_c[:nb] = pack_counts(np.where(block_c == FO_CLOSED_SAVED, np.uint8(FO_CLOSED), block_c))
        elif node_u[:, ND_FO].any() or block_c.any():
            raise ValueError("octree arrays hold free-only counts but the map's free_only_cap is 0")
        tree.bk_i[nb:] = -1
        m = tree.meta
        m[M_NODES_HW] = m[M_NODES_LIVE] = nn
        m[M_BLOCKS_HW] = m[M_BLOCKS_LIVE] = nb
        m[M_NODES_FREE] = m[M_BLOCKS_FREE] = 0
        _rebuild_index(tree.arrays())
        return tree


def pack_counts(counts: np.ndarray) -> np.ndarray:
    """(b, 512) per-cell free-only counts (0..15) as the pool's (b, 256) packed bytes."""
    c = np.asarray(counts, np.uint8).reshape(-1, BLOCK_COUNT_BYTES, 2)
    return np.ascontiguousarray(c[..., 0] | (c[..., 1] << 4))


def unpack_counts(packed: np.ndarray) -> np.ndarray:
    """The pool's (b, 256) packed free-only counts as (b, 512), one uint8 per cell."""
    p = np.asarray(packed, np.uint8)
    return np.stack([p & 15, p >> 4], axis=-1).reshape(p.shape[0], BLOCK_CELLS)


def _block_cells(pool: np.ndarray, blocks: np.ndarray, scale: np.ndarray, counts: bool = False) -> np.ndarray:
    """A copy of the cell rows ``blocks`` of a block pool (``bk_o``, ``bk_w`` or ``bk_c``),
    with the cells past a coarse block's ``(8 >> s)^3`` zeroed (they are unused).
    ``counts``: the pool is ``bk_c``, whose packed counts come one byte per cell, closed
    as :data:`FO_CLOSED_SAVED` (the file format)."""
    out = pool[blocks]  # fancy indexing: already copies
    if counts:
        out = unpack_counts(out)
        out[out == FO_CLOSED] = FO_CLOSED_SAVED
    for s in range(1, 4):  # no full-size mask
        rows = np.flatnonzero(scale == s)
        if rows.size:
            out[rows, (8 >> s) ** 3:] = 0
    return out


def _cell_bands(pool: np.ndarray, blocks: np.ndarray, scale: np.ndarray, band: int, counts: bool = False) -> RowChunks:
    """:func:`_block_cells` as a :class:`RowChunks` of bands of ``band`` blocks."""
    def bands():
        for start in range(0, blocks.shape[0], band):
            rows = slice(start, start + band)
            yield _block_cells(pool, blocks[rows], scale[rows], counts)

    return RowChunks(pool.dtype, (int(blocks.shape[0]), BLOCK_CELLS), bands)
