"""Octree structure operations for tests, called from Python on a whole octree.

Each function takes an :class:`~pdcmap.mapping.octree.OctreeArrays` (``Octree.arrays()``)
and calls the compiled helper of the same name in :mod:`pdcmap.mapping.octree`, which
takes the arrays one by one (as the kernels pass them).
"""

from __future__ import annotations

import numpy as np

from pdcmap._numba import njit
from pdcmap.mapping import octree as ot


@njit(cache=True)
def find_node(tree, level, x, y, z):
    """Node id at (level, x, y, z), or -1."""
    dense, linfo, hkeys, hvals = tree.index
    return ot.find_node(dense, linfo, hkeys, hvals, tree.meta, level, x, y, z)


@njit(cache=True)
def index_insert(tree, level, x, y, z, value):
    """Index (level, x, y, z) -> value (reserve room first)."""
    dense, linfo, hkeys, hvals = tree.index
    ot.index_insert(dense, linfo, hkeys, hvals, tree.meta, level, x, y, z, value)


@njit(cache=True)
def index_remove(tree, level, x, y, z):
    """Remove (level, x, y, z) from the index."""
    dense, linfo, hkeys, hvals = tree.index
    ot.index_remove(dense, linfo, hkeys, hvals, tree.meta, level, x, y, z)


@njit(cache=True)
def find_or_make_node(tree, level, x, y, z):
    """Id of the node at (level, x, y, z), created with missing ancestors if needed."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    dense, linfo, hkeys, hvals = tree.index
    return ot.find_or_make_node(nd_f, nd_u, nd_i, nd_free, dense, linfo, hkeys, hvals, tree.meta, level, x, y, z)


@njit(cache=True)
def find_or_make_block(tree, bx, by, bz, scale):
    """(block id, created) at block coordinates (bx, by, bz)."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    return ot.find_or_make_block(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, tree.block_counts,
                                 dense, linfo, hkeys, hvals, tree.meta, bx, by, bz, scale)


@njit(cache=True)
def release_block(tree, bid):
    """Detach block ``bid`` from its node and free it."""
    ot.release_block(tree.blocks.i, tree.blocks.free, tree.nodes.i, tree.meta, bid)


@njit(cache=True)
def refresh(tree, nid, saturated, w_max, stack):
    """Summarise node ``nid``; prune it if saturated free."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    ot.refresh(nd_f, nd_u, nd_i, nd_free, bk_o, bk_w, bk_f, bk_i, bk_free, tree.block_counts, dense, linfo, hkeys,
               hvals, tree.meta, nid, saturated, w_max, stack)


@njit(cache=True)
def voxel_value(tree, vx, vy, vz):
    """(o, w) at finest voxel (vx, vy, vz)."""
    nd_f, nd_u, nd_i, nd_free = tree.nodes
    bk_o, bk_w, bk_f, bk_i, bk_free = tree.blocks
    dense, linfo, hkeys, hvals = tree.index
    return ot.voxel_value(nd_f, nd_u, nd_i, bk_o, bk_w, bk_i, dense, linfo, hkeys, hvals, tree.meta, vx, vy, vz)


def free_children(t, counts=None):
    """Eight level-3 children of the root's first level-4 octant, each saturated free
    (o = -96 - c, w = 20) with free-only count ``counts[c]`` when given, summarised;
    returns (arrays, stack, children node ids)."""
    t.reserve(64, 16)
    T = t.arrays()
    stack = np.empty(t.nd_f.shape[0], np.int32)
    kids = []
    for c in range(8):
        x, y, z = ot.child_coords(0, 0, 0, c)
        n = find_or_make_node(T, 3, x, y, z)
        t.nd_f[n, ot.ND_O] = -96.0 - c
        t.nd_u[n, ot.ND_W] = 20
        if counts is not None:
            t.nd_u[n, ot.ND_FO] = counts[c]
        refresh(T, n, -95.0, 20, stack)
        kids.append(n)
    return T, stack, kids
