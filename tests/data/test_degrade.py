"""Sensor degradation: Nguyen noise statistics, range, material, grazing, shadow and edge holes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdcmap.data.degrade import (
    DegradationConfig,
    blur_kernel,
    coherent_uniform_field,
    degrade_depth,
    degrade_rgb,
    edge_aware_blur,
    nguyen_sigma,
)
from pdcmap.data.frame import (
    BOUNDARY_OCCLUSION,
    HOLE_EDGE,
    HOLE_GRAZING,
    HOLE_MATERIAL,
    HOLE_NO_SURFACE,
    HOLE_NONE,
    HOLE_RANGE,
    HOLE_SHADOW,
    Intrinsics,
)

H, W = 120, 160
K = Intrinsics(fx=130.0, fy=130.0, cx=79.5, cy=59.5, width=W, height=H)
PLAIN = np.array([[False, False, False]])
# Only the effect under test: every other hole source off.
QUIET = dict(base_dropout=0.0, specular_dropout=0.0, dark_dropout=0.0, transparent_dropout=0.0,
             edge_band_px=0, projector_shadows=False, grazing_angle_deg=89.9, grazing_jitter_deg=0.0,
             min_range=0.1, max_range=50.0)


def _wall(z: float, h: int = H, w: int = W):
    depth = np.full((h, w), z, dtype=np.float32)
    normals = np.zeros((h, w, 3), dtype=np.float32)
    normals[..., 2] = -1.0
    return depth, normals, np.zeros((h, w), np.int32)


def test_nguyen_sigma_values_and_angle_term():
    cfg = DegradationConfig()
    assert np.isclose(nguyen_sigma(0.4), 0.0012)
    assert np.isclose(nguyen_sigma(2.0), 0.0012 + 0.0019 * 1.6**2)
    # No angle term up to 60 degrees, the published one beyond.
    assert np.isclose(nguyen_sigma(2.0, math.radians(59.0)), nguyen_sigma(2.0))
    th = math.radians(70.0)
    extra = 1e-4 * th**2 / (math.sqrt(2.0) * (math.pi / 2 - th) ** 2)
    assert np.isclose(nguyen_sigma(2.0, th, cfg), nguyen_sigma(2.0) + extra)


@pytest.mark.parametrize("z", [1.5, 3.0, 5.0])
def test_noise_std_matches_the_nguyen_model_after_blur(z):
    depth, normals, mat = _wall(z, 240, 320)
    k = Intrinsics(fx=260.0, fy=260.0, cx=159.5, cy=119.5, width=320, height=240)
    cfg = DegradationConfig(**QUIET)
    raw, cause = degrade_depth(depth, normals, mat, PLAIN, k, np.random.default_rng(0), cfg)
    assert np.all(cause == HOLE_NONE)
    err = (raw - depth).astype(np.float64)
    sigma = nguyen_sigma(z)  # fronto-parallel wall: incidence < 60 deg everywhere
    assert abs(err.std() / sigma - 1) < 0.05
    assert abs(err.mean()) < 5 * sigma / math.sqrt(err.size / 4)
    # The blur correlates neighbours (it is there), and without compensation shrinks the std.
    assert np.corrcoef(err[:, :-1].ravel(), err[:, 1:].ravel())[0, 1] > 0.1
    raw2, _ = degrade_depth(depth, normals, mat, PLAIN, k, np.random.default_rng(0),
                            DegradationConfig(**QUIET, compensate_blur=False))
    expected = math.sqrt(float(np.sum(blur_kernel(0.5) ** 2)))
    assert abs((raw2 - depth).std() / sigma - expected) < 0.05


def test_blur_does_not_mix_across_depth_discontinuities():
    depth = np.full((20, 20), 2.0, np.float32)
    depth[:, 10:] = 4.0
    depth[5, 5] = 0.0
    out = edge_aware_blur(depth, 0.5, 0.05)
    assert np.all(out[:, :10][depth[:, :10] > 0] == pytest.approx(2.0))
    assert np.all(out[:, 10:] == pytest.approx(4.0))
    assert out[5, 5] == 0.0


def test_range_limits_drop_near_and_far_depth():
    depth, normals, mat = _wall(3.0)
    depth[:, :50] = 0.5
    depth[:, 110:] = 7.5
    cfg = DegradationConfig(**{**QUIET, "min_range": 0.8, "max_range": 6.0})
    raw, cause = degrade_depth(depth, normals, mat, PLAIN, K, np.random.default_rng(1), cfg)
    assert np.all(raw[:, :50] == 0) and np.all(cause[:, :50] == HOLE_RANGE)
    assert np.all(raw[:, 110:] == 0) and np.all(cause[:, 110:] == HOLE_RANGE)
    mid = raw[:, 52:108]
    assert np.all((mid >= 0.8) & (mid <= 6.0))


def test_specular_material_loses_most_pixels_in_coherent_blobs():
    depth, normals, mat = _wall(2.5)
    mat[:, W // 2:] = 1
    flags = np.array([[False, False, False], [True, False, False]])
    cfg = DegradationConfig(**{**QUIET, "specular_dropout": 0.85})
    raw, cause = degrade_depth(depth, normals, mat, flags, K, np.random.default_rng(2), cfg)
    spec = mat == 1
    assert (raw[spec] > 0).mean() < 0.3
    assert np.all(cause[spec & (raw == 0)] == HOLE_MATERIAL)
    assert (raw[~spec] > 0).mean() > 0.99
    # Dark material at 50 %: holes come in blobs (a hole's neighbours are mostly holes).
    flags = np.array([[False, True, False]])
    _, cause = degrade_depth(depth, normals, np.zeros_like(mat), flags, K, np.random.default_rng(3),
                             DegradationConfig(**{**QUIET, "dark_dropout": 0.5, "blob_scale_px": 20.0}))
    hole = cause == HOLE_MATERIAL
    assert 0.35 < hole.mean() < 0.65
    both = hole[1:-1, 1:-1] & hole[:-2, 1:-1] & hole[2:, 1:-1] & hole[1:-1, :-2] & hole[1:-1, 2:]
    assert both.sum() / hole[1:-1, 1:-1].sum() > 0.6  # independent pixels would give 0.06


def test_coherent_field_is_uniform():
    f = coherent_uniform_field((200, 300), 6.0, np.random.default_rng(0))
    assert f.min() >= 0 and f.max() <= 1
    hist = np.histogram(f, bins=5, range=(0, 1))[0] / f.size
    assert np.all(np.abs(hist - 0.2) < 0.06)


def test_grazing_incidence_drops_pixels():
    depth, normals, mat = _wall(2.0)
    # Tilt the surface normal of the right half to 85 deg from every ray (about), left 40 deg.
    dirs = np.stack(np.broadcast_arrays((np.arange(W) - K.cx)[None, :] / K.fx,
                                        (np.arange(H) - K.cy)[:, None] / K.fy, np.ones((1, 1))), axis=-1)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    perp = np.cross(dirs, [0.0, 1.0, 0.0])
    perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
    for cols, angle in ((slice(0, W // 2), 40.0), (slice(W // 2, W), 85.0)):
        a = math.radians(angle)
        normals[:, cols] = -np.cos(a) * dirs[:, cols] + np.sin(a) * perp[:, cols]
    cfg = DegradationConfig(**{**QUIET, "grazing_angle_deg": 80.0, "grazing_jitter_deg": 3.0})
    raw, cause = degrade_depth(depth, normals, mat, PLAIN, K, np.random.default_rng(4), cfg)
    assert np.all(cause[:, W // 2:] == HOLE_GRAZING)
    assert np.all(raw[:, : W // 2] > 0)


def test_shadow_and_edge_holes_are_labelled():
    depth, normals, mat = _wall(3.0)
    depth[40:80, 60:100] = 1.5
    boundary = np.zeros((H, W), np.uint8)
    inner = np.zeros((H, W), bool)
    inner[40:80, 60:100] = True
    from scipy import ndimage

    boundary[inner & ~ndimage.binary_erosion(inner)] = BOUNDARY_OCCLUSION
    shadow = np.zeros((H, W), bool)
    shadow[40:80, 55:60] = True
    cfg = DegradationConfig(**{**QUIET, "projector_shadows": True, "edge_band_px": 1, "edge_dropout": 1.0})
    raw, cause = degrade_depth(depth, normals, mat, PLAIN, K, np.random.default_rng(5), cfg, boundary=boundary,
                               shadow=shadow)
    assert np.all(cause[shadow] == HOLE_SHADOW)
    band = ndimage.binary_dilation(boundary == BOUNDARY_OCCLUSION, np.ones((3, 3))) & ~shadow
    assert np.all(cause[band] == HOLE_EDGE)
    assert np.all(cause[~band & ~shadow] == HOLE_NONE)


def test_glass_is_seen_through_or_dropped():
    depth, normals, mat = _wall(1.5)
    behind = np.full((H, W), 4.0, np.float32)
    flags = np.array([[False, False, True]])
    cfg = DegradationConfig(**{**QUIET, "transparent_dropout": 0.5})
    raw, cause = degrade_depth(depth, normals, mat, flags, K, np.random.default_rng(6), cfg, depth_behind=behind)
    seen = raw > 0
    assert 0.3 < seen.mean() < 0.7
    assert np.abs(np.median(raw[seen]) - 4.0) < 0.01  # the wall behind, not the pane
    assert np.abs(raw[seen] - 4.0).max() < 0.3
    assert np.all(cause[~seen] == HOLE_MATERIAL)
    # Nothing behind the pane: the see-through part has no surface.
    raw, cause = degrade_depth(depth, normals, mat, flags, K, np.random.default_rng(6), cfg,
                               depth_behind=np.zeros_like(behind))
    assert np.all(raw == 0)
    assert set(np.unique(cause)) == {HOLE_MATERIAL, HOLE_NO_SURFACE}


def test_every_invalid_pixel_has_a_cause_and_results_are_deterministic():
    depth, normals, mat = _wall(2.0)
    depth[:, :8] = 9.0
    depth[:10] = 0  # no surface
    mat[60:, 80:] = 1
    flags = np.array([[False, False, False], [True, True, False]])
    cfg = DegradationConfig()
    a, ca = degrade_depth(depth, normals, mat, flags, K, np.random.default_rng(7), cfg)
    b, cb = degrade_depth(depth, normals, mat, flags, K, np.random.default_rng(7), cfg)
    c, _ = degrade_depth(depth, normals, mat, flags, K, np.random.default_rng(8), cfg)
    assert np.array_equal(a, b) and np.array_equal(ca, cb) and not np.array_equal(a, c)
    assert a.dtype == np.float32 and ca.dtype == np.uint8
    assert np.array_equal(a == 0, ca != HOLE_NONE)
    assert np.all(ca[:10] == HOLE_NO_SURFACE)
    assert np.all(ca[10:, :8] == HOLE_RANGE)
    off, coff = degrade_depth(depth, normals, mat, flags, K, np.random.default_rng(7), DegradationConfig(enabled=False))
    assert np.array_equal(off, depth) and np.array_equal(coff == HOLE_NO_SURFACE, depth == 0)


def test_rgb_noise_is_small_and_seeded():
    rgb = np.full((30, 40, 3), 120, np.uint8)
    a = degrade_rgb(rgb, np.random.default_rng(0))
    assert a.dtype == np.uint8 and np.array_equal(a, degrade_rgb(rgb, np.random.default_rng(0)))
    assert 0.5 < (a.astype(float) - 120).std() < 4.0


def test_size_mismatch_is_an_error():
    depth, normals, mat = _wall(2.0, 10, 10)
    with pytest.raises(ValueError, match="intrinsics"):
        degrade_depth(depth, normals, mat, PLAIN, K, np.random.default_rng(0))
