"""Mesh accuracy: mean distance from points on one mesh to another."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdcmap.errors import DataError
from pdcmap.evaluation.mesh_accuracy import (
    mesh_accuracy,
    point_to_mesh_distance,
    read_mesh,
    sample_surface,
)


def grid_plane(n: int = 10, size: float = 2.0, z: float = 0.0, x0: float = 0.0):
    xs = np.linspace(0, size, n + 1) + x0
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    vertices = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return vertices, faces


@pytest.mark.parametrize("shift", [0.0, 0.013, 0.05, 0.4])
def test_shifted_plane_accuracy_is_the_shift(shift):
    ref = grid_plane(z=0.0)
    ev = grid_plane(z=shift)
    assert mesh_accuracy(ref, ev, n_samples=5000, seed=3) == pytest.approx(shift, abs=1e-5)


def test_far_from_origin_keeps_precision():
    ref = grid_plane(z=1000.0, x0=2000.0)
    ev = grid_plane(z=1000.01, x0=2000.0)
    assert mesh_accuracy(ref, ev, n_samples=2000) == pytest.approx(0.01, abs=1e-4)


def test_partial_overlap_counts_lateral_gaps():
    # The evaluated plane covers one quadrant of the reference: points in the two side
    # quadrants lie at a lateral distance uniform on [0, 1] m (mean 0.5), points in the
    # far quadrant at sqrt(u^2 + v^2) (mean 0.7652), so the mean is (0 + 0.5 + 0.5 +
    # 0.7652) / 4 = 0.4413 m.
    ref = grid_plane(size=2.0)
    ev = grid_plane(size=1.0)
    acc = mesh_accuracy(ref, ev, n_samples=40000, seed=0)
    assert acc == pytest.approx(0.4413, abs=0.01)


def test_sampling_is_seeded_and_uniform_by_area():
    v, f = grid_plane(size=2.0)
    a = sample_surface(v, f, 4000, seed=5)
    b = sample_surface(v, f, 4000, seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, sample_surface(v, f, 4000, seed=6))
    assert a[:, :2].min() >= 0 and a[:, :2].max() <= 2.0
    # Uniform: about a quarter of the points in each quadrant.
    q = ((a[:, 0] < 1) & (a[:, 1] < 1)).mean()
    assert q == pytest.approx(0.25, abs=0.03)


def test_empty_meshes_give_nan_and_inf():
    ref = grid_plane()
    empty = (np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    assert math.isnan(mesh_accuracy(ref, empty))
    assert math.isnan(mesh_accuracy(empty, ref))
    assert np.isinf(point_to_mesh_distance(np.zeros((3, 3)), *empty)).all()


def test_read_mesh_errors(tmp_path):
    with pytest.raises(DataError, match="not found"):
        read_mesh(tmp_path / "missing.ply")
    import trimesh

    v, f = grid_plane(n=2)
    path = tmp_path / "plane.ply"
    trimesh.Trimesh(v, f, process=False).export(path)
    rv, rf = read_mesh(path)
    assert rv.shape == v.shape and rf.shape == f.shape
