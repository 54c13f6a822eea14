"""Mesh accuracy: mean distance from points on one mesh to another (DESIGN.md §3.7).

The protocol's accuracy samples points uniformly (by area, seeded) on the reference
map's mesh and measures their unsigned distance to the evaluated map's mesh with
Open3D's ``RaycastingScene.compute_distance`` (an exact point-to-triangle distance over
a BVH). Against the true scene mesh of a synthetic sequence the direction is reversed:
points on the *evaluated* mesh to the scene, since the scene mesh also holds surfaces no
camera ever saw.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from pdcmap._open3d import open3d  # imports Open3D when first called
from pdcmap.errors import DataError


def as_mesh(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float64, faces (F, 3) int64)`` from a tuple or a mesh object."""
    if isinstance(mesh, tuple) and len(mesh) >= 2:
        vertices, faces = mesh[0], mesh[1]
    elif hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        vertices, faces = mesh.vertices, mesh.faces
    elif hasattr(mesh, "vertices") and hasattr(mesh, "triangles"):  # open3d TriangleMesh
        vertices, faces = mesh.vertices, mesh.triangles
    else:
        raise TypeError(f"cannot read a mesh from {type(mesh).__name__}")
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return vertices, faces


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` points uniformly distributed by area on a triangle mesh.

    Parameters
    ----------
    vertices : ndarray, (V, 3)
    faces : ndarray, (F, 3) int
    n : int
        Number of points.
    seed : int
        Seed of the sampling (same seed -> same points).

    Returns
    -------
    ndarray, (n, 3) float64; empty when the mesh has no area.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0 or n <= 0:
        return np.zeros((0, 3))
    area = _triangle_areas(vertices, faces)
    total = area.sum()
    if not np.isfinite(total) or total <= 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(faces), size=n, p=area / total)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    a, b, c = (vertices[faces[tri, i]] for i in range(3))  # the sampled triangles only
    return a + u[:, None] * (b - a) + v[:, None] * (c - a)


def _triangle_areas(vertices: np.ndarray, faces: np.ndarray, chunk: int = 1 << 18) -> np.ndarray:
    """(F,) float64 triangle areas, computed ``chunk`` faces at a time (the corner
    arrays of a mesh with millions of faces would take gigabytes at once)."""
    area = np.empty(len(faces), np.float64)
    for start in range(0, len(faces), chunk):
        f = faces[start:start + chunk]
        a, b, c = (vertices[f[:, i]] for i in range(3))
        area[start:start + len(f)] = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return area


def point_to_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unsigned distance (m) from each point to the nearest point of a triangle mesh.

    Returns
    -------
    ndarray, (N,) float64; ``inf`` everywhere when the mesh has no triangles.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(faces) == 0:
        return np.full(len(points), np.inf)
    if len(points) == 0:
        return np.zeros(0)
    o3d = open3d()
    # Open3D works in float32: centre both on the points so precision does not depend
    # on how far the scene lies from the world origin.
    centre = points.mean(axis=0)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(np.asarray(vertices) - centre, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
    )
    d = scene.compute_distance(
        o3d.core.Tensor(np.ascontiguousarray(points - centre, dtype=np.float32)))
    return d.numpy().astype(np.float64)


def mesh_accuracy(source: Any, target: Any, n_samples: int = 100_000, seed: int = 0) -> float:
    """Mean distance (m) from points sampled on ``source`` to the ``target`` mesh.

    Parameters
    ----------
    source, target : (vertices, faces) or mesh object
        For the protocol's accuracy, ``source`` is the reference map's mesh and
        ``target`` the evaluated map's.
    n_samples : int
        Points sampled on ``source`` (by area).
    seed : int

    Returns
    -------
    float
        Mean distance; NaN when either mesh is empty (no surface to measure).
    """
    sv, sf = as_mesh(source)
    return mean_distance_to_mesh(sample_surface(sv, sf, n_samples, seed), target)


def mean_distance_to_mesh(points: np.ndarray, target: Any) -> float:
    """Mean distance (m) from ``points`` (N, 3) to the ``target`` mesh; NaN when there
    are no points or the mesh has no triangles (:func:`mesh_accuracy` with the points
    already sampled, to sample a mesh once for several targets)."""
    tv, tf = as_mesh(target)
    if len(points) == 0 or len(tf) == 0:
        return math.nan
    return float(point_to_mesh_distance(points, tv, tf).mean())


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh (PLY/OBJ/...) as ``(vertices, faces)``.

    Raises
    ------
    DataError
        If the file is missing or holds no triangles.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "mesh file not found")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on bad files
        raise DataError(path, f"cannot read mesh ({exc})") from None
    vertices, faces = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        raise DataError(path, "mesh has no triangles")
    return vertices, faces


def scene_mesh_accuracy(evaluated: Any, scene: Any, n_samples: int = 100_000, seed: int = 0) -> float:
    """Mean distance (m) from points on the evaluated mesh to the true scene mesh."""
    return mesh_accuracy(evaluated, scene, n_samples=n_samples, seed=seed)
