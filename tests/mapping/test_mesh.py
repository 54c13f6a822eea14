"""Marching-cubes meshes of occupancy grids and maps (DESIGN §3.5)."""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest
import trimesh

from fake_maps import DenseFakeMap, grid_centres, sphere_map
from pdcmap.mapping.mesh import merge_mesh_pieces, mesh_from_grid, mesh_map, mesh_pieces, read_ply, write_ply


def _canonical(vertices, faces):
    """A mesh as a set of triangles (rounded coordinates, rotation-invariant)."""
    tris = np.round(vertices[faces], 9)
    out = set()
    for t in tris:
        rows = [tuple(r) for r in t]
        k = rows.index(min(rows))
        out.add(tuple(rows[k:] + rows[:k]))
    return out


def test_sphere_is_closed_outward_and_on_the_surface():
    m = sphere_map(n=32, voxel_size=0.05, radius=0.5)
    vertices, faces = mesh_from_grid(m.o, m.observed_grid, m.origin, m.voxel_size)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0  # normals out of occupied space
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * 0.5**3, rel=0.02)
    distance = np.abs(np.linalg.norm(vertices, axis=1) - 0.5)
    assert distance.max() < m.voxel_size
    edges = np.linalg.norm(vertices[faces] - vertices[faces[:, [1, 2, 0]]], axis=2)
    assert edges.max() <= np.sqrt(3) * m.voxel_size + 1e-12  # each triangle within one cube
    # Field is linear in r across the surface: vertices are much better than a voxel.
    assert np.median(distance) < 0.05 * m.voxel_size


def test_box_with_saturated_field_vertices_within_a_voxel():
    n, vs = 32, 0.04
    origin = np.full(3, -n / 2 * vs)
    x, y, z = grid_centres(n, vs, origin)
    half = np.array([0.3, 0.2, 0.25])
    # Signed distance to the box surface, positive inside; saturated like a real map.
    inside = np.minimum.reduce([half[0] - np.abs(x), half[1] - np.abs(y), half[2] - np.abs(z)])
    o = np.clip(20 * inside / vs, -100, 100).astype(np.float32)
    vertices, faces = mesh_from_grid(o, np.ones_like(o, bool), origin, vs)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    q = np.abs(vertices) - half
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    surface_distance = np.where(outside > 0, outside, -np.max(q, axis=1))
    assert surface_distance.max() < vs
    extent = vertices.max(axis=0) - vertices.min(axis=0)
    assert np.all(np.abs(extent - 2 * half) < 2 * vs)


def test_no_face_where_a_corner_is_unobserved():
    m = sphere_map(n=32, voxel_size=0.05, radius=0.5)
    full_v, full_f = mesh_from_grid(m.o, m.observed_grid, m.origin, m.voxel_size)
    observed = m.observed_grid.copy()
    observed[20:, :, :] = False  # voxel centres with x > 0.2 m unobserved
    observed[5, 5:27, 5:27] = False  # and one interior slab crossing the sphere
    vertices, faces = mesh_from_grid(m.o, observed, m.origin, m.voxel_size)
    assert 0 < len(faces) < len(full_f)
    # Every face's cube (voxel-centre lattice) has all 8 corners observed.
    grid = (vertices[faces].mean(axis=1) - m.origin) / m.voxel_size - 0.5
    cube = np.floor(grid).astype(int)
    for di in (0, 1):
        for dj in (0, 1):
            for dk in (0, 1):
                assert observed[cube[:, 0] + di, cube[:, 1] + dj, cube[:, 2] + dk].all()
    assert vertices[:, 0].max() <= m.origin[0] + 19.5 * m.voxel_size + 1e-9
    assert not trimesh.Trimesh(vertices, faces, process=False).is_watertight


def test_no_face_without_an_occupied_corner():
    o = np.full((8, 8, 8), -3.0, np.float32)
    o[3:5, 3:5, 3:5] = 0.0  # exactly at the iso-level, but not occupied
    vertices, faces = mesh_from_grid(o, np.ones_like(o, bool), np.zeros(3), 0.1)
    assert vertices.shape == (0, 3) and faces.shape == (0, 3)
    vertices, faces = mesh_from_grid(o, np.zeros_like(o, bool), np.zeros(3), 0.1)
    assert len(faces) == 0


def test_vertices_interpolate_linearly_in_o():
    o = np.full((4, 4, 4), -1.0, np.float32)
    o[2:] = 3.0  # crossing between x samples 1 and 2 at t = 1/4
    vertices, faces = mesh_from_grid(o, np.ones_like(o, bool), np.array([1.0, 2.0, 3.0]), 0.5)
    assert len(faces) > 0
    np.testing.assert_allclose(vertices[:, 0], 1.0 + (1.25 + 0.5) * 0.5, atol=1e-12)


def test_mesh_map_chunks_stitch_exactly():
    m = sphere_map(n=32, voxel_size=0.05, radius=0.55, centre=(0.03, -0.02, 0.01))
    whole_v, whole_f = mesh_from_grid(m.o, m.observed_grid, m.origin, m.voxel_size)
    for chunk in (7, 16, 200):
        vertices, faces = mesh_map(m, chunk_voxels=chunk)
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        assert mesh.is_watertight, chunk
        assert len(vertices) == len(whole_v) and len(faces) == len(whole_f)
        assert _canonical(vertices, faces) == _canonical(whole_v, whole_f)


def test_mesh_pieces_outlive_the_map_and_merge_to_its_mesh():
    m = sphere_map(n=32, voxel_size=0.05, radius=0.55, centre=(0.03, -0.02, 0.01))
    expected = mesh_map(m, chunk_voxels=16)
    pieces = mesh_pieces(m, chunk_voxels=16)
    alive = weakref.ref(m)
    del m
    gc.collect()
    assert alive() is None  # the pieces hold nothing of the map: it can go before the merge
    vertices, faces = merge_mesh_pieces(pieces)
    np.testing.assert_array_equal(vertices, expected[0])
    np.testing.assert_array_equal(faces, expected[1])
    assert pieces.faces == []  # released as merged


def test_mesh_map_box_and_empty_map():
    m = sphere_map(n=32, voxel_size=0.05, radius=0.5)
    vertices, faces = mesh_map(m, lo=np.array([-1.0, -1.0, 0.0]), hi=np.array([1.0, 1.0, 1.0]), chunk_voxels=9)
    assert len(faces) > 0 and vertices[:, 2].min() >= -m.voxel_size
    empty = DenseFakeMap(np.zeros((8, 8, 8), np.float32), np.zeros((8, 8, 8), bool), 0.1, np.zeros(3))
    vertices, faces = mesh_map(empty)
    assert vertices.shape == (0, 3) and faces.shape == (0, 3)
    free = DenseFakeMap(np.full((8, 8, 8), -50, np.float32), np.ones((8, 8, 8), bool), 0.1, np.zeros(3))
    assert len(mesh_map(free)[1]) == 0


def test_ply_round_trip_and_trimesh_reads_it(tmp_path):
    m = sphere_map(n=16, voxel_size=0.1, radius=0.5)
    vertices, faces = mesh_from_grid(m.o, m.observed_grid, m.origin, m.voxel_size)
    path = write_ply(tmp_path / "sub" / "mesh.ply", vertices, faces)
    v2, f2 = read_ply(path)
    np.testing.assert_array_equal(f2, faces)
    np.testing.assert_allclose(v2, vertices, atol=1e-6)
    loaded = trimesh.load(path, process=False)
    assert len(loaded.vertices) == len(vertices) and len(loaded.faces) == len(faces)
    assert loaded.is_watertight
    # Empty meshes are valid PLY files too.
    v3, f3 = read_ply(write_ply(tmp_path / "empty.ply", np.zeros((0, 3)), np.zeros((0, 3), int)))
    assert v3.shape == (0, 3) and f3.shape == (0, 3)


def test_ply_rejects_bad_input(tmp_path):
    from pdcmap.errors import DataError

    with pytest.raises(ValueError):
        write_ply(tmp_path / "bad.ply", np.zeros((3, 3)), np.array([[0, 1, 3]]))
    assert not (tmp_path / "bad.ply").exists()
    path = write_ply(tmp_path / "ok.ply", np.eye(3), np.array([[0, 1, 2]]))
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(DataError, match="ok.ply"):
        read_ply(path)
    (tmp_path / "text.ply").write_text("hello")
    with pytest.raises(DataError, match="not a PLY"):
        read_ply(tmp_path / "text.ply")
