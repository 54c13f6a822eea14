"""Surface meshes of an occupancy map: marching cubes on o = L * w at iso-level 0.

DESIGN §3.5: a face only where all 8 corners of its cube are observed and at least one
is occupied; vertices interpolated linearly in o along the cube edge. The samples of
the field are the voxel centres, so a grid whose voxel ``[0, 0, 0]`` has its minimum
corner at ``origin`` has sample ``[i, j, k]`` at ``origin + (i + 0.5, j + 0.5, k + 0.5)
* voxel_size``.

scikit-image does the marching cubes (Lewiner); we then recompute every vertex in
float64 from the two corner values of its edge and key it by that edge, which makes the
vertices exact linear interpolations, lets faces be filtered per cube, and lets meshes
of neighbouring chunks of a large map be stitched without cracks (shared edges give
identical keys). Faces are oriented with normals pointing out of occupied space, into
free space.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from skimage.measure import marching_cubes

from pdcmap.errors import DataError
from pdcmap.io_utils import atomic_open

# Keys of vertices that sit exactly on a grid corner (both values at the iso-level).
_CORNER_AXIS = 3


def mesh_from_grid(
    o: np.ndarray, observed: np.ndarray, origin: np.ndarray | tuple[float, float, float], voxel_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """Marching-cubes mesh of a dense occupancy grid.

    Parameters
    ----------
    o : (X, Y, Z) float array
        Occupancy log-odds o = L * w per voxel (positive = occupied, negative = free).
    observed : (X, Y, Z) bool array
        Whether each voxel was ever observed; cubes with an unobserved corner get no face.
    origin : (3,) float
        World coordinates (m) of the minimum corner of voxel ``[0, 0, 0]`` (as returned
        by ``OccupancyMap.dense_grid``); samples are at voxel centres.
    voxel_size : float
        Edge of a voxel (m).

    Returns
    -------
    vertices : (V, 3) float64
        World coordinates (m).
    faces : (F, 3) int64
        Vertex indices, counter-clockwise seen from free space (normals point out of
        occupied space).
    """
    o = np.asarray(o)
    observed = np.asarray(observed, dtype=bool)
    if o.ndim != 3 or o.shape != observed.shape:
        raise ValueError(f"o and observed must be 3-D arrays of one shape, got {o.shape} and {observed.shape}")
    keys, positions, faces = _mesh_pieces(o, observed, np.zeros(3, np.int64), np.array(o.shape) + 1)
    vertices, faces = _merge_pieces([keys], [positions], [faces])
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    return origin + (vertices + 0.5) * float(voxel_size), faces


class MeshPieces(NamedTuple):
    """A map's marching-cubes pieces, chunk by chunk, before their vertices are shared
    (:func:`mesh_pieces`; :func:`merge_mesh_pieces` makes the mesh).

    Attributes
    ----------
    keys, positions, faces : list of ndarray
        Per chunk with faces: vertex keys (int64, equal on the shared edges of
        neighbouring chunks), vertex positions (float64, voxel units of the map) and
        faces (int64, into the chunk's vertices).
    origin : (3,) float64
        The map's minimum corner (m).
    voxel_size : float
        The map's finest voxel edge (m).
    """

    keys: list
    positions: list
    faces: list
    origin: np.ndarray
    voxel_size: float


def mesh_map(
    occupancy_map: Any,
    lo: np.ndarray | None = None,
    hi: np.ndarray | None = None,
    chunk_voxels: int = 128,
) -> tuple[np.ndarray, np.ndarray]:
    """Marching-cubes mesh of an occupancy map (DESIGN §3.5), built chunk by chunk.

    ``merge_mesh_pieces(mesh_pieces(occupancy_map, ...))``: a caller that has no further
    use for the map can let it go between the two, before the merge's memory peak.

    Parameters
    ----------
    occupancy_map : OccupancyMap
        Needs ``leaves()`` (or ``occupied_leaves()``), ``dense_grid(lo, hi)``,
        ``origin``, ``voxel_size`` and ``size_voxels``.
    lo, hi : (3,) float, optional
        World box (m) to mesh; default the bounding box of the observed leaves.
    chunk_voxels : int
        Edge of the dense chunks (voxels) fetched with ``dense_grid``; bounds memory
        to about 5 * (chunk_voxels + 1)^3 bytes per chunk. Chunks holding no occupied
        leaf are skipped (they cannot hold a face).

    Returns
    -------
    vertices : (V, 3) float64
        World coordinates (m).
    faces : (F, 3) int64
        Vertex indices, normals pointing into free space.
    """
    return merge_mesh_pieces(mesh_pieces(occupancy_map, lo, hi, chunk_voxels))


def mesh_pieces(
    occupancy_map: Any,
    lo: np.ndarray | None = None,
    hi: np.ndarray | None = None,
    chunk_voxels: int = 128,
) -> MeshPieces:
    """The marching-cubes pieces of an occupancy map, chunk by chunk (parameters as
    :func:`mesh_map`); they no longer refer to the map."""
    if chunk_voxels < 2:
        raise ValueError(f"chunk_voxels must be at least 2, got {chunk_voxels}")
    voxel_size = float(occupancy_map.voxel_size)
    map_origin = np.asarray(occupancy_map.origin, dtype=np.float64).reshape(3)
    pieces = MeshPieces([], [], [], map_origin.copy(), voxel_size)
    size = np.broadcast_to(np.asarray(occupancy_map.size_voxels, dtype=np.int64), (3,))
    # Only occupied leaves matter here; OccupancyMap lists them much faster than all leaves.
    occupied_leaves = getattr(occupancy_map, "occupied_leaves", None)
    leaves = occupied_leaves() if callable(occupied_leaves) else occupancy_map.leaves()
    log_odds = np.asarray(leaves.log_odds).reshape(-1)
    seen = np.asarray(leaves.observed, dtype=bool).reshape(-1)
    occupied = seen & (log_odds > 0)
    if not occupied.any():
        return pieces
    coords = np.asarray(leaves.coords, dtype=np.int64).reshape(-1, 3)
    extent = np.asarray(leaves.size, dtype=np.int64).reshape(-1)

    # Sample (voxel) index box [a, b) in the map frame: the observed bounding box.
    a, b = _observed_voxel_box(occupancy_map, coords, extent, seen, map_origin, voxel_size)
    if lo is not None:
        a = np.maximum(a, np.floor((np.asarray(lo, np.float64) - map_origin) / voxel_size).astype(np.int64))
    if hi is not None:
        b = np.minimum(b, np.ceil((np.asarray(hi, np.float64) - map_origin) / voxel_size).astype(np.int64))
    a = np.clip(a, 0, size)
    b = np.clip(b, 0, size)
    if np.any(b - a < 2):
        return pieces

    wanted = _chunks_with_occupied(coords[occupied], extent[occupied], a, b, chunk_voxels)
    # The leaves are not needed past here; a map with millions of occupied leaves holds
    # hundreds of MB in them, which would otherwise stay alive through the merge's peak.
    del leaves, log_odds, seen, occupied, coords, extent

    key_dims = size + 1
    for chunk in np.argwhere(wanted):
        start = a + chunk * chunk_voxels
        # Cubes with minimum corner in [start, start + C) need samples up to start + C.
        stop = np.minimum(start + chunk_voxels + 1, b)
        if np.any(stop - start < 2):
            continue
        o, observed = _dense_block(occupancy_map, start, stop, map_origin, voxel_size)
        keys, positions, faces = _mesh_pieces(o, observed, start, key_dims)
        if len(faces):
            pieces.keys.append(keys)
            pieces.positions.append(positions)
            pieces.faces.append(faces)
    return pieces


def merge_mesh_pieces(pieces: MeshPieces) -> tuple[np.ndarray, np.ndarray]:
    """The mesh of :func:`mesh_pieces` (what :func:`mesh_map` returns). Empties the
    piece lists as it goes (each piece is released once copied)."""
    if not pieces.faces:
        return _empty_mesh()
    vertices, faces = _merge_pieces(pieces.keys, pieces.positions, pieces.faces)
    # origin + (vertices + 0.5) * voxel_size, in place (the same operations in the same order)
    vertices += 0.5
    vertices *= pieces.voxel_size
    vertices += pieces.origin
    return vertices, faces


def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Write a triangle mesh as binary little-endian PLY, atomically.

    Parameters
    ----------
    path : str or Path
        Destination ``.ply`` file.
    vertices : (V, 3) float
        Vertex coordinates (m); stored as float32 (``float``), the type every PLY
        reader accepts (sub-micrometre steps at the 15 m scale of a map).
    faces : (F, 3) int
        Vertex indices; stored as ``list uchar int``.

    Returns
    -------
    Path
        The written path.
    """
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"face indices must lie in [0, {len(vertices)}), got {faces.min()}..{faces.max()}")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by pdcmap\n"
        f"element vertex {len(vertices)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    face_records = np.empty(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face_records["n"] = 3
    face_records["idx"] = faces
    path = Path(path)
    with atomic_open(path, "wb") as handle:
        handle.write(header)
        handle.write(vertices.astype("<f4").tobytes())
        handle.write(face_records.tobytes())
    return path


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh from a binary PLY file (as written by :func:`write_ply`).

    Supports binary little- and big-endian files whose vertices have fixed-size
    properties including x, y, z and whose faces are one ``list`` property of
    triangles (other elements must come after the faces).

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Raises
    ------
    DataError
        If the file is missing, not a binary PLY, or truncated.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(path, f"cannot read PLY file: {exc.strerror or exc}") from None
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply") or end < 0:
        raise DataError(path, "not a PLY file (no 'ply' ... 'end_header' header)")
    lines = data[:end].decode("ascii", errors="replace").splitlines()
    body = memoryview(data)[end + len(b"end_header\n"):]
    order = None
    elements: list[tuple[str, int, list[list[str]]]] = []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(words[1])
            if order is None:
                raise DataError(path, f"unsupported PLY format {words[1]!r} (binary only)")
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
    if order is None:
        raise DataError(path, "PLY header has no format line")
    vertices = np.zeros((0, 3))
    faces = np.zeros((0, 3), np.int64)
    offset = 0
    try:
        for name, count, props in elements:
            if name == "vertex":
                dtype = np.dtype([(p[-1], order + _PLY_TYPES[p[0]]) for p in props])
                records = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
                offset += dtype.itemsize * count
                vertices = np.stack([records[c].astype(np.float64) for c in ("x", "y", "z")], axis=1)
            elif name == "face":
                if len(props) != 1 or props[0][0] != "list":
                    raise DataError(path, "PLY faces must have exactly one list property")
                count_type, index_type = order + _PLY_TYPES[props[0][1]], order + _PLY_TYPES[props[0][2]]
                dtype = np.dtype([("n", count_type), ("idx", index_type, (3,))])
                records = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
                if count and np.any(records["n"] != 3):
                    raise DataError(path, "PLY faces must all be triangles")
                offset += dtype.itemsize * count
                faces = records["idx"].astype(np.int64)
            else:
                break
    except (ValueError, KeyError) as exc:
        raise DataError(path, f"truncated or malformed PLY body ({exc})") from None
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise DataError(path, "PLY face indices out of range")
    return vertices, faces


# --------------------------------------------------------------------------- helpers


def _empty_mesh() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((0, 3), np.float64), np.zeros((0, 3), np.int64)


def _mesh_pieces(
    o: np.ndarray, observed: np.ndarray, index_offset: np.ndarray, key_dims: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces of one dense block, with vertices keyed by their global grid edge.

    Returns ``keys (V,) int64``, ``positions (V, 3) float64`` in global sample units,
    and ``faces (F, 3)`` indexing them (vertices not yet shared between blocks).
    """
    empty = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    if min(o.shape) < 2:
        return empty
    field = np.where(observed, o, 0.0).astype(np.float64)
    # A cube (by its minimum corner) may hold faces iff all 8 corners are observed and
    # at least one is occupied.
    corners = [(slice(i, i + o.shape[0] - 1), slice(j, j + o.shape[1] - 1), slice(k, k + o.shape[2] - 1))
               for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    occupied = observed & (field > 0)
    cube_ok = np.logical_and.reduce([observed[c] for c in corners]) & np.logical_or.reduce(
        [occupied[c] for c in corners])
    if not cube_ok.any():
        return empty
    # Crop to the cubes that may hold faces. (skimage's own ``mask`` is not used: with
    # masked-out cubes it can emit faces whose vertices belong to other cubes.)
    lo = np.argwhere(cube_ok).min(axis=0)
    hi = np.argwhere(cube_ok).max(axis=0) + 2
    box = tuple(slice(l, h) for l, h in zip(lo, hi))
    sub_field, sub_ok = field[box], cube_ok[tuple(slice(l, h - 1) for l, h in zip(lo, hi))]
    try:
        verts, faces, _, _ = marching_cubes(
            sub_field, level=0.0, allow_degenerate=False, gradient_direction="ascent")
    except (RuntimeError, ValueError):  # no crossing at all
        return empty
    if not len(faces):
        return empty

    # Identify each vertex's edge from skimage's (float32) position: two coordinates are
    # integers, the third is corner + t. Vertices within 1e-4 voxel of a grid corner are
    # snapped to it (keyed by the corner; the threshold is far above float32 error, so
    # every chunk decides alike). The others are recomputed in float64 as exact linear
    # interpolations in o along their edge.
    verts = verts.astype(np.float64)
    nearest = np.rint(verts)
    frac = np.abs(verts - nearest)
    rows = np.arange(len(verts))
    axis = np.argmax(frac, axis=1)
    on_edge = frac[rows, axis] >= 1e-4
    corner = nearest.astype(np.int64)
    corner[rows[on_edge], axis[on_edge]] = np.floor(verts[rows[on_edge], axis[on_edge]]).astype(np.int64)
    axis[~on_edge] = _CORNER_AXIS
    positions = corner.astype(np.float64)
    e_rows, e_axis = rows[on_edge], axis[on_edge]
    c0 = corner[on_edge]
    c1 = c0.copy()
    c1[np.arange(len(c1)), e_axis] += 1
    v0 = sub_field[c0[:, 0], c0[:, 1], c0[:, 2]]
    v1 = sub_field[c1[:, 0], c1[:, 1], c1[:, 2]]
    skimage_t = verts[e_rows, e_axis] - c0[np.arange(len(c0)), e_axis]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(v0 != v1, v0 / (v0 - v1), skimage_t)
    positions[e_rows, e_axis] += np.clip(t, 0.0, 1.0)

    # Keep faces whose cube passes the test; the cube is where the centroid lies, and
    # every vertex of a face must lie on that cube.
    triangles = positions[faces]
    cube = np.floor(triangles.mean(axis=1)).astype(np.int64)
    cube = np.clip(cube, 0, np.array(sub_ok.shape) - 1)
    in_cube = np.all((triangles >= cube[:, None, :] - 1e-9) & (triangles <= cube[:, None, :] + 1 + 1e-9), axis=(1, 2))
    faces = faces[in_cube & sub_ok[cube[:, 0], cube[:, 1], cube[:, 2]]]

    global_corner = corner + lo + index_offset
    keys = ((global_corner[:, 0] * key_dims[1] + global_corner[:, 1]) * key_dims[2] + global_corner[:, 2]) * 4 + axis
    positions += lo + index_offset
    return keys, positions, faces.astype(np.int64)


def _merge_pieces(
    keys: list[np.ndarray], positions: list[np.ndarray], faces: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate blocks, share vertices with equal keys, drop degenerate faces.

    The lists are emptied as they are concatenated (their pieces are not kept twice).
    """
    if not faces or not sum(len(f) for f in faces):
        return _empty_mesh()
    base = np.cumsum([0] + [len(k) for k in keys[:-1]])
    all_faces = np.concatenate([f + b for f, b in zip(faces, base)])
    faces.clear()
    all_keys = np.concatenate(keys)
    keys.clear()
    all_positions = np.concatenate(positions)
    positions.clear()
    _, first, inverse = np.unique(all_keys, return_index=True, return_inverse=True)
    del all_keys
    all_faces = inverse.reshape(-1)[all_faces]
    del inverse
    degenerate = (all_faces[:, 0] == all_faces[:, 1]) | (all_faces[:, 1] == all_faces[:, 2]) | (
        all_faces[:, 0] == all_faces[:, 2])
    all_faces = all_faces[~degenerate]
    # Lewiner's ambiguous cases can emit one triangle twice (scikit-image issue #8109).
    # (int32 corners where they fit: the same order at half the memory of this peak.)
    narrow = np.int32 if len(first) <= np.iinfo(np.int32).max else np.int64
    corners = np.sort(all_faces.astype(narrow), axis=1)
    order = np.lexsort((corners[:, 2], corners[:, 1], corners[:, 0]))
    ordered = corners[order]
    del corners
    repeat = np.zeros(len(order), bool)
    repeat[1:] = np.all(ordered[1:] == ordered[:-1], axis=1)
    del ordered
    all_faces = all_faces[np.sort(order[~repeat])]
    del order, repeat
    # The vertices the faces use, in ascending order, renumbered 0.. (what np.unique with
    # return_inverse gives, without sorting every face corner).
    used = np.flatnonzero(np.bincount(all_faces.reshape(-1), minlength=len(first)))
    number = np.full(len(first), -1, np.int64)
    number[used] = np.arange(len(used))
    vertices = all_positions[first[used]]
    del all_positions, first, used
    # Renumbered in place (every index is valid, so "clip" never clips; it only spares
    # the buffered copy of "raise"): one face array at the peak instead of two.
    np.take(number, all_faces, out=all_faces, mode="clip")
    return vertices, all_faces


def _chunks_with_occupied(
    coords: np.ndarray, extent: np.ndarray, a: np.ndarray, b: np.ndarray, chunk: int
) -> np.ndarray:
    """Boolean grid of chunks whose samples [a + kC, a + (k+1)C] meet an occupied leaf."""
    n_chunks = np.maximum((b - a - 1 + chunk - 1) // chunk, 1)
    wanted = np.zeros(tuple(n_chunks), bool)
    if not len(coords):
        return wanted
    first = coords - a
    last = first + (extent[:, None] - 1)
    if first.min() < 0 or np.any(last.max(axis=0) >= b - a):  # clip to the box
        first, last = np.maximum(first, 0), np.minimum(last, b - a - 1)
        inside = np.all(last >= first, axis=1)
        first, last = first[inside], last[inside]
    # Sample s belongs to chunks k with kC <= s <= (k+1)C: usually one chunk, two on
    # a chunk boundary.
    k_lo = np.clip((first - 1) // chunk, 0, n_chunks - 1)
    k_lo = np.where(first % chunk == 0, k_lo, np.minimum(first // chunk, n_chunks - 1))
    k_hi = np.clip(last // chunk, 0, n_chunks - 1)
    wanted[k_hi[:, 0], k_hi[:, 1], k_hi[:, 2]] = True
    several = np.any(k_lo != k_hi, axis=1)
    for lo_k, hi_k in zip(k_lo[several], k_hi[several]):
        wanted[lo_k[0]:hi_k[0] + 1, lo_k[1]:hi_k[1] + 1, lo_k[2]:hi_k[2] + 1] = True
    return wanted


def _observed_voxel_box(
    occupancy_map: Any, coords: np.ndarray, extent: np.ndarray, seen: np.ndarray, map_origin: np.ndarray,
    voxel_size: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Voxel box [a, b) (map frame) of the observed space."""
    bounds = getattr(occupancy_map, "observed_bounds", None)
    if callable(bounds):  # OccupancyMap keeps it as a summary: much cheaper than leaves
        box = bounds()
        if box is not None:
            return (np.rint((np.asarray(box[0]) - map_origin) / voxel_size).astype(np.int64),
                    np.rint((np.asarray(box[1]) - map_origin) / voxel_size).astype(np.int64))
    if not seen.all():
        coords, extent = coords[seen], extent[seen]
    return coords.min(axis=0), (coords + extent[:, None]).max(axis=0)


def _dense_block(
    occupancy_map: Any, start: np.ndarray, stop: np.ndarray, map_origin: np.ndarray, voxel_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """Voxels [start, stop) (map frame) of the map as dense (o, observed) arrays."""
    # Ask for a box strictly inside the wanted voxels' outer faces and strictly
    # enclosing their centres, so any reasonable voxel-selection rule returns them.
    lo_m = map_origin + (start + 0.25) * voxel_size
    hi_m = map_origin + (stop - 0.25) * voxel_size
    o, observed, origin_m = occupancy_map.dense_grid(lo_m, hi_m)
    got = np.rint((np.asarray(origin_m, np.float64) - map_origin) / voxel_size).astype(np.int64)
    lo = start - got
    hi = stop - got
    if np.any(lo < 0) or np.any(hi > np.array(o.shape)):
        raise RuntimeError(
            f"dense_grid returned voxels {got}..{got + np.array(o.shape)} for a request of {start}..{stop}")
    box = tuple(slice(l, h) for l, h in zip(lo, hi))
    return np.asarray(o)[box], np.asarray(observed, bool)[box]


# The name OccupancyMap.mesh() calls.
mesh_from_map = mesh_map
