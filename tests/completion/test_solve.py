"""The normal-guided least-squares solve of the holes, on hand-made depth images."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion.geometry import pixel_rays, smallest_eigenvectors
from pdcmap.completion.solve import SolveSettings, pair_weights_from_image, solve_holes, solve_holes_coarse

INTR = (60.0, 60.0, 39.5, 29.5)
SHAPE = (60, 80)


def plane_depth(normal, offset, intrinsics=INTR, shape=SHAPE):
    """Depth of the camera-frame plane ``normal . x + offset = 0`` on each pixel's ray."""
    rays = pixel_rays(intrinsics, shape)
    return -offset / (rays @ np.asarray(normal, dtype=np.float64))


def tilted_plane():
    n = np.array([0.3, -0.5, -1.0])
    n /= np.linalg.norm(n)
    depth = plane_depth(n, 3.0)
    assert np.all((depth > 1) & (depth < 8))
    return depth, np.broadcast_to(n, SHAPE + (3,)).copy()


def test_solve_recovers_a_tilted_plane_in_a_hole():
    truth, normals = tilted_plane()
    raw = truth.copy()
    raw[15:45, 20:60] = 0.0  # a hole of 1200 pixels
    out = solve_holes(raw, normals, INTR, init=np.full(SHAPE, 2.0))
    assert np.all(out[raw > 0] == truth[raw > 0])  # measurements are kept
    assert np.abs(out - truth).max() < 2e-3 * truth.max()
    # with the smoothness term off, the plane is exact
    exact = solve_holes(raw, normals, INTR, settings=SolveSettings(smoothness=0.0))
    assert np.abs(exact - truth).max() < 1e-4


def test_without_normals_the_solve_is_a_smooth_fill_not_the_plane():
    truth, normals = tilted_plane()
    raw = truth.copy()
    raw[15:45, 20:60] = 0.0
    smooth = solve_holes(raw, np.zeros_like(normals), INTR)
    guided = solve_holes(raw, normals, INTR)
    hole = raw == 0
    assert np.abs(guided - truth)[hole].max() < 0.2 * np.abs(smooth - truth)[hole].max()


def test_a_low_weight_line_keeps_a_step_a_step():
    depth = np.full(SHAPE, 2.0)
    depth[:, 40:] = 4.0
    raw = depth.copy()
    raw[20:40, 30:50] = 0.0  # the hole straddles the step
    normals = np.broadcast_to([0.0, 0.0, -1.0], SHAPE + (3,)).copy()
    weight = np.ones(SHAPE)
    weight[:, 39] = 0.0  # the occlusion boundary: column 39's pixels are cut off from their neighbours
    out = solve_holes(raw, normals, INTR, weight=weight)
    off_boundary = np.ones(SHAPE, dtype=bool)
    off_boundary[:, 39] = False
    assert np.abs(out - depth)[off_boundary].max() < 1e-3
    ramp = solve_holes(raw, normals, INTR)  # without the boundary the hole blends both sides
    assert np.abs(ramp - depth).max() > 0.3


def test_plane_priors_pull_towards_their_depth():
    truth, normals = tilted_plane()
    raw = np.zeros(SHAPE)
    raw[:, :3] = truth[:, :3]
    far = np.where(raw > 0, 0.0, truth)
    out = solve_holes(raw, np.zeros_like(normals), INTR, prior=far, prior_weight=np.full(SHAPE, 10.0))
    assert np.abs(out - truth)[:, 10:].max() < 0.02


def test_coarse_solve_is_close_to_the_full_one():
    truth, normals = tilted_plane()
    raw = truth.copy()
    raw[15:45, 20:60] = 0.0
    coarse = solve_holes_coarse(raw, normals, INTR, factor=2)
    assert np.all(coarse[raw > 0] == truth[raw > 0])
    assert np.abs(coarse - truth).max() < 0.01 * truth.max()
    assert np.array_equal(solve_holes_coarse(raw, normals, INTR, factor=1), solve_holes(raw, normals, INTR))
    with pytest.raises(ValueError, match="factor"):
        solve_holes_coarse(raw, normals, INTR, factor=0)


def test_bad_shapes_and_settings_are_refused():
    depth = np.ones(SHAPE)
    with pytest.raises(ValueError, match="normals"):
        solve_holes(depth, np.zeros((2, 2, 3)), INTR)
    with pytest.raises(ValueError, match="weight"):
        solve_holes(depth, np.zeros(SHAPE + (3,)), INTR, weight=np.ones((3, 3)))
    with pytest.raises(ValueError, match="smoothness"):
        SolveSettings(smoothness=-1.0)


def test_pair_weights_take_the_smaller_pixel_weight():
    w = np.array([[1.0, 0.5], [0.2, 1.0]])
    assert pair_weights_from_image(w).tolist() == [0.5, 0.2, 0.2, 0.5]


def test_smallest_eigenvectors_match_eigh():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(500, 3, 3))
    cov = x @ x.transpose(0, 2, 1)
    cov[0] = np.diag([2e-3, 1e-3, 1e-9])  # a flat patch: one tiny eigenvalue
    vectors, variance = smallest_eigenvectors(cov)
    values, reference = np.linalg.eigh(cov)
    assert np.allclose(np.abs(np.einsum("ij,ij->i", vectors, reference[:, :, 0])), 1.0, atol=1e-9)
    assert np.allclose(variance, values[:, 0], atol=1e-12)
    assert np.allclose(np.abs(vectors[0]), [0, 0, 1])
