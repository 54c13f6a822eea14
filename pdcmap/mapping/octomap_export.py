"""Export an occupancy map as an OctoMap binary tree (``.bt``).

OctoMap (Hornung et al. 2013) stores a tree of depth 16 over a key space of 65536
cells per axis, at resolution ``res``; the cell with key ``k`` spans world
``[(k - 32768) * res, (k - 32767) * res)`` on its axis, so the world origin is a corner
between cells at the centre of the key space. The binary format keeps only the
maximum-likelihood state of each leaf (occupied or free; unknown space is absent), two
bits per child, depth first.

Placement convention (how the pdcmap cube goes into OctoMap's key space):

- OctoMap's resolution is the map's finest voxel size.
- World coordinates are kept: pdcmap voxel ``i`` (map frame, finest units, world min
  corner ``origin + i * voxel_size``) becomes OctoMap key ``i + key_offset`` with
  ``key_offset = 32768 + round(origin / voxel_size)`` per axis. When ``origin`` is a
  multiple of the voxel size (the default origin, ``-map_size / 2``, always is) the
  OctoMap cells coincide exactly with the pdcmap voxels, and a world point queried in
  OctoMap (``search``) lands in the same cell as in pdcmap. Otherwise the exported
  cells are shifted by ``shift_m = round(origin / voxel_size) * voxel_size - origin``
  (under half a voxel), reported in :class:`OctomapPlacement` and in the file's
  header comment.
- Map leaves (coarse cells of size 2^s voxels) become OctoMap nodes at depth 16 - s
  when their keys are aligned to 2^s; otherwise (an origin that is not a multiple of
  2^s voxels) a leaf is cut into the largest aligned cubes that tile it. With the
  default origin only a leaf spanning the whole cube is cut (into its 8 octants).
- A leaf is occupied when it is observed and o > ``occupied_above`` (default 0, as
  DESIGN §3.3), free when observed and not occupied, and left out (unknown) when
  unobserved. Eight sibling leaves of one state are merged into their parent, as
  OctoMap's own writer does (``prune``), so the file is what OctoMap would write for
  the same maximum-likelihood map. An OctoMap reader gives occupied cells its
  clamping maximum and free cells its clamping minimum.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pdcmap.io_utils import atomic_open

TREE_DEPTH = 16
KEY_CENTRE = 1 << (TREE_DEPTH - 1)  # 32768
_FREE, _OCCUPIED, _INNER = 1, 2, 3  # the two-bit child codes of the binary format
_MAX_CELLS = 200_000_000


@dataclass(frozen=True)
class OctomapPlacement:
    """Where an exported map sits in OctoMap's key space.

    Attributes
    ----------
    resolution : float
        OctoMap resolution (m) = the map's voxel size.
    key_offset : (3,) int64
        OctoMap key of pdcmap voxel (0, 0, 0) per axis.
    shift_m : (3,) float64
        World offset (m) of the exported cells relative to the pdcmap voxels (zero when
        the map origin is a multiple of the voxel size).
    n_nodes : int
        Nodes in the written tree (the ``size`` of the ``.bt`` header).
    n_leaves : int
        Leaf nodes (occupied + free) in the written tree.
    """

    resolution: float
    key_offset: np.ndarray
    shift_m: np.ndarray
    n_nodes: int
    n_leaves: int

    def world_to_key(self, points: np.ndarray) -> np.ndarray:
        """OctoMap keys (N, 3) int64 of world points (m), as OctoMap computes them."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return np.floor(points / self.resolution).astype(np.int64) + KEY_CENTRE


def export_octomap(occupancy_map: Any, path: str | Path, occupied_above: float = 0.0) -> OctomapPlacement:
    """Write ``occupancy_map`` as an OctoMap binary ``.bt`` file, atomically.

    Parameters
    ----------
    occupancy_map : OccupancyMap
        Needs ``leaves()``, ``voxel_size``, ``origin`` and ``size_voxels``.
    path : str or Path
        Destination file (``.bt``).
    occupied_above : float
        Log-odds o above which an observed leaf is exported as occupied.

    Returns
    -------
    OctomapPlacement
        The placement and tree size (see the module docstring for the convention).

    Raises
    ------
    ValueError
        If the map does not fit in OctoMap's key range at this resolution.
    """
    voxel_size = float(occupancy_map.voxel_size)
    origin = np.asarray(occupancy_map.origin, dtype=np.float64).reshape(3)
    size_voxels = np.broadcast_to(np.asarray(occupancy_map.size_voxels, np.int64), (3,))
    origin_voxels = np.rint(origin / voxel_size).astype(np.int64)
    key_offset = KEY_CENTRE + origin_voxels
    shift_m = origin_voxels * voxel_size - origin
    shift_m[np.abs(shift_m) < 1e-9 * voxel_size] = 0.0  # rounding noise of origin / voxel_size
    if np.any(key_offset < 0) or np.any(key_offset + size_voxels > (1 << TREE_DEPTH)):
        raise ValueError(
            f"map cube (origin {origin.tolist()} m, {size_voxels.tolist()} voxels of {voxel_size} m) does not fit "
            f"in OctoMap's key range of {1 << TREE_DEPTH} cells per axis centred on the world origin")

    leaves = occupancy_map.leaves()
    seen = np.asarray(leaves.observed, bool).reshape(-1)
    keys = np.asarray(leaves.coords, np.int64).reshape(-1, 3)
    sizes = np.asarray(leaves.size, np.int64).reshape(-1)
    log_odds = np.asarray(leaves.log_odds).reshape(-1)
    if not seen.all():
        keys, sizes, log_odds = keys[seen], sizes[seen], log_odds[seen]
    keys = keys + key_offset
    states = np.where(log_odds > occupied_above, _OCCUPIED, _FREE).astype(np.int8)
    if np.any(sizes < 1) or np.any(sizes & (sizes - 1)):
        raise ValueError("leaf sizes must be powers of two")
    levels = np.log2(sizes).round().astype(np.int8)

    keys, levels, states = _aligned_cells(keys, levels, states)
    morton = _morton(keys)
    order = np.argsort(morton, kind="stable")
    morton, levels, states = _prune_sorted(morton[order], levels[order], states[order])
    data, n_nodes = _encode_tree(morton, TREE_DEPTH - levels.astype(np.int64), states)

    header = (
        "# Octomap OcTree binary file\n"
        "# (feel free to add / change comments, but leave the first line as it is!)\n"
        f"# pdcmap export: key_offset {' '.join(map(str, key_offset.tolist()))}, "
        f"shift_m {' '.join(repr(float(s)) for s in shift_m)}, occupied_above {occupied_above!r}\n"
        "id OcTree\n"
        f"size {n_nodes}\n"
        f"res {voxel_size!r}\n"
        "data\n"
    ).encode("ascii")
    with atomic_open(Path(path), "wb") as handle:
        handle.write(header)
        handle.write(data)
    return OctomapPlacement(resolution=voxel_size, key_offset=key_offset, shift_m=shift_m,
                            n_nodes=n_nodes, n_leaves=len(morton))


# --------------------------------------------------------------------------- helpers


def _aligned_cells(
    keys: np.ndarray, levels: np.ndarray, states: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut cells whose keys are not multiples of their size into aligned dyadic cubes.

    A cell [k, k + 2^s) per axis is tiled by the maximal aligned dyadic intervals of
    that range on each axis; each product box is cut into cubes of its smallest edge.
    Cells of one size share their misalignment (map leaves are aligned in the map
    frame), so the tiling is computed once per distinct (size, residue).
    """
    coarse = np.flatnonzero(levels > 0)  # single voxels are always aligned
    if not np.any(keys[coarse] % (np.int64(1) << levels[coarse].astype(np.int64))[:, None]):
        return keys, levels, states  # every cell already aligned (the usual case)
    out_keys, out_levels, out_states = [], [], []
    total = 0
    for level in np.unique(levels):
        pick = levels == level
        size = 1 << int(level)
        indices = np.flatnonzero(pick)
        residue = keys[indices] % size
        code = (residue[:, 0] * size + residue[:, 1]) * size + residue[:, 2]
        if np.all(code == code[0]):  # the usual case: leaves aligned in the map frame
            groups, inverse = residue[:1], np.zeros(len(code), np.int64)
        else:
            _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
            groups, inverse = residue[first], inverse.reshape(-1)
        for g, r in enumerate(groups):
            members = indices if len(groups) == 1 else indices[inverse == g]
            if not r.any():
                offsets, cube_levels = np.zeros((1, 3), np.int64), np.array([level], np.int64)
            else:
                offsets, cube_levels = _tile_shifted_cube(r, size)
            total += len(members) * len(offsets)
            if total > _MAX_CELLS:
                raise ValueError(
                    f"export needs over {_MAX_CELLS} OctoMap cells; choose a map origin that is a multiple of "
                    f"a larger power of two voxels (e.g. the default -map_size/2)")
            out_keys.append((keys[members, None, :] + offsets[None, :, :]).reshape(-1, 3))
            out_levels.append(np.broadcast_to(cube_levels.astype(np.int8), (len(members), len(offsets))).reshape(-1))
            out_states.append(np.repeat(states[members], len(offsets)))
    if not out_keys:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int8), np.zeros(0, np.int8)
    return np.concatenate(out_keys), np.concatenate(out_levels), np.concatenate(out_states)


def _dyadic_pieces(start: int, length: int) -> list[tuple[int, int]]:
    """Maximal aligned dyadic intervals (offset from start, level) tiling [start, start+length)."""
    pieces = []
    position, end = start, start + length
    while position < end:
        level = (position & -position).bit_length() - 1 if position else TREE_DEPTH
        while (1 << level) > end - position:
            level -= 1
        pieces.append((position - start, level))
        position += 1 << level
    return pieces


def _tile_shifted_cube(residue: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Aligned cubes (offsets (P, 3), levels (P,)) tiling [r, r + size)^3 shifted to 0."""
    per_axis = [_dyadic_pieces(int(r), size) for r in residue]
    offsets, levels = [], []
    for ox, lx in per_axis[0]:
        for oy, ly in per_axis[1]:
            for oz, lz in per_axis[2]:
                level = min(lx, ly, lz)
                n = [1 << (l - level) for l in (lx, ly, lz)]
                grid = np.stack(np.meshgrid(*[np.arange(c) << level for c in n], indexing="ij"), -1).reshape(-1, 3)
                offsets.append(grid + (ox, oy, oz))
                levels.append(np.full(len(grid), level, np.int64))
    return np.concatenate(offsets).astype(np.int64), np.concatenate(levels)


def _prune_sorted(
    morton: np.ndarray, levels: np.ndarray, states: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge every eight sibling cells of one state into their parent, bottom up.

    Cells are disjoint and sorted by the Morton code of their minimum corner, so the
    eight children of a parent, when all present at one level, are consecutive; a
    merged parent keeps its first child's code and place, so the order is kept.
    """
    levels = levels.copy()
    for level in range(TREE_DEPTH - 1):
        step = np.int64(1) << (3 * level)
        n = len(morton)
        first = np.flatnonzero((levels[: max(n - 7, 0)] == level) & ((morton[: max(n - 7, 0)] & (8 * step - 1)) == 0))
        if not len(first):
            continue
        uniform = morton[first + 7] - morton[first] == 7 * step
        for j in range(1, 8):
            uniform &= (levels[first + j] == level) & (states[first + j] == states[first])
        first = first[uniform]
        if not len(first):
            continue
        levels[first] = level + 1
        keep = np.ones(n, bool)
        keep[(first[:, None] + np.arange(1, 8)).reshape(-1)] = False
        morton, levels, states = morton[keep], levels[keep], states[keep]
    return morton, levels, states


def _spread_bits(v: np.ndarray) -> np.ndarray:
    """Insert two zero bits between the low 16 bits of each value (uint64)."""
    v = v.astype(np.uint64) & np.uint64(0xFFFF)
    v = (v | (v << np.uint64(16))) & np.uint64(0x0000FF0000FF)
    v = (v | (v << np.uint64(8))) & np.uint64(0x00F00F00F00F)
    v = (v | (v << np.uint64(4))) & np.uint64(0x0C30C30C30C3)
    v = (v | (v << np.uint64(2))) & np.uint64(0x249249249249)
    return v


def _morton(keys: np.ndarray) -> np.ndarray:
    """48-bit Morton codes (int64) of 16-bit keys: bit 3b + a holds bit b of axis a.

    This is OctoMap's child numbering (x adds 1, y 2, z 4), so sorting by code visits
    a tree depth first, children in index order.
    """
    code = _spread_bits(keys[:, 0]) | (_spread_bits(keys[:, 1]) << np.uint64(1)) | (
        _spread_bits(keys[:, 2]) << np.uint64(2))
    return code.astype(np.int64)


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    if not len(values):
        return values
    new = np.empty(len(values), bool)
    new[0] = True
    np.not_equal(values[1:], values[:-1], out=new[1:])
    return values[new]


def _encode_tree(morton: np.ndarray, depths: np.ndarray, states: np.ndarray) -> tuple[bytes, int]:
    """OctoMap binary stream (two bytes per inner node, pre-order) and node count.

    ``morton`` must be sorted (leaf cells, disjoint); ``depths`` are OctoMap depths.
    """
    if not len(morton):
        return b"", 0
    if np.any(depths < 1):
        raise ValueError("a leaf at depth 0 (the whole key space) cannot be written")
    # Inner nodes at each depth d, by their Morton prefix (code >> 3 (16 - d)); prefixes
    # of a sorted array are sorted, so no further sort is needed.
    inner = [_sorted_unique(morton[depths > d] >> (3 * (TREE_DEPTH - d))) for d in range(TREE_DEPTH)]
    words = [np.zeros(len(p), np.int64) for p in inner]
    for d in range(TREE_DEPTH - 1):
        # Children at depth d + 1 that are inner nodes.
        child = inner[d + 1]
        parent_index = np.searchsorted(inner[d], child >> 3)
        np.add.at(words[d], parent_index, np.int64(_INNER) << (2 * (child & 7)))
    for d in range(TREE_DEPTH):
        at = depths == d + 1
        child = morton[at] >> (3 * (TREE_DEPTH - d - 1))
        parent_index = np.searchsorted(inner[d], child >> 3)
        np.add.at(words[d], parent_index, states[at].astype(np.int64) << (2 * (child & 7)))
    # Pre-order: sort all inner nodes by their full Morton code, parents first.
    full = np.concatenate([p << (3 * (TREE_DEPTH - d)) for d, p in enumerate(inner)])
    node_depth = np.concatenate([np.full(len(p), d, np.int64) for d, p in enumerate(inner)])
    all_words = np.concatenate(words)
    order = np.lexsort((node_depth, full))
    stream = all_words[order].astype("<u2").tobytes()  # low byte = children 0-3 first
    return stream, int(len(all_words) + len(morton))
