"""Ray casting: the numba BVH answers as Embree does, and stands in for it without Open3D."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.data import raycast
from pdcmap.data.raycast import BVHCaster, EmbreeCaster, build_bvh, make_caster
from pdcmap.data.render import RenderConfig
from pdcmap.data.scenes import make_scene
from pdcmap.data.synth import SynthConfig, generate_sequence

# One triangle in the plane z = 2: corners (0, 0), (1, 0), (0, 1).
TRI_V = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, 1.0, 2.0]])
TRI_F = np.array([[0, 1, 2]])

needs_open3d = pytest.mark.skipif(not raycast.open3d_available(), reason="Open3D (the Embree backend) is absent")


def _random_rays(scene, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    o = lo + (hi - lo) * (0.1 + 0.8 * rng.random((n, 3)))
    d = rng.normal(size=(n, 3))
    d *= rng.uniform(0.2, 3.0, (n, 1)) / np.linalg.norm(d, axis=1, keepdims=True)  # not unit: t scales
    return np.hstack([o, d]).astype(np.float32)


def test_one_triangle_hits_misses_and_distances_in_direction_units():
    c = BVHCaster(TRI_V, TRI_F)
    rays = np.array([[0.2, 0.2, 0.0, 0.0, 0.0, 1.0],    # hit at t = 2
                     [0.2, 0.2, 0.0, 0.0, 0.0, 4.0],    # the same ray, 4x longer direction: t = 0.5
                     [0.2, 0.2, 3.0, 0.0, 0.0, -1.0],   # from the other side: t = 1
                     [0.8, 0.8, 0.0, 0.0, 0.0, 1.0],    # outside the triangle
                     [0.2, 0.2, 3.0, 0.0, 0.0, 1.0],    # pointing away
                     [0.2, 0.2, 0.0, 1.0, 0.0, 0.0]],   # parallel to the plane
                    np.float32)
    t, f = c.cast(rays)
    assert np.allclose(t[:3], [2.0, 0.5, 1.0]) and np.all(f[:3] == 0)
    assert np.all(np.isinf(t[3:])) and np.all(f[3:] == -1)
    occ = c.occluded(rays[:2], 0.0, 1.0)
    assert occ.tolist() == [False, True]  # t = 2 is beyond the segment, t = 0.5 within it


def test_an_empty_mesh_hits_nothing():
    c = BVHCaster(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    t, f = c.cast(np.array([[0, 0, 0, 0, 0, 1]], np.float32))
    assert np.isinf(t[0]) and f[0] == -1
    assert not c.occluded(np.array([[0, 0, 0, 0, 0, 1]], np.float32)).any()


def test_the_bvh_covers_every_triangle_once_and_boxes_contain_children():
    scene = make_scene("office", 11)
    lo, hi, child, start, count, order = build_bvh(scene.vertices, scene.faces)
    assert np.array_equal(np.sort(order), np.arange(len(scene.faces)))
    leaves = child < 0
    assert count[leaves].sum() == len(scene.faces) and count[leaves].max() <= 4
    inner = np.flatnonzero(~leaves)
    for c in (child[inner], child[inner] + 1):
        assert np.all(lo[c] >= lo[inner] - 1e-9) and np.all(hi[c] <= hi[inner] + 1e-9)


@needs_open3d
@pytest.mark.parametrize("family", ["kitchen", "hall"])
def test_numba_answers_as_embree_does_on_a_scene(family):
    scene = make_scene(family, 3000004)
    rays = _random_rays(scene, 20000)
    te, fe = EmbreeCaster(scene.vertices, scene.faces).cast(rays)
    tb, fb = BVHCaster(scene.vertices, scene.faces).cast(rays)
    assert np.array_equal(np.isfinite(te), np.isfinite(tb))
    hit = np.isfinite(te)
    assert hit.mean() > 0.5
    assert np.allclose(tb[hit], te[hit], rtol=1e-5, atol=1e-6)
    assert np.mean(fb[hit] == fe[hit]) > 0.999  # ties on shared edges may name either triangle
    for tfar in (1.0, 4.0):
        oe = EmbreeCaster(scene.vertices, scene.faces).occluded(rays, 0.0, tfar)
        ob = BVHCaster(scene.vertices, scene.faces).occluded(rays, 0.0, tfar)
        assert np.mean(oe == ob) > 0.9995
        assert np.array_equal(ob, tb < tfar) or np.mean(ob == (tb < tfar)) > 0.9995
    assert ob.any()


def test_make_caster_picks_numba_without_open3d(monkeypatch):
    monkeypatch.setattr(raycast, "open3d_available", lambda: False)
    assert isinstance(make_caster(TRI_V, TRI_F, "auto"), BVHCaster)
    assert isinstance(make_caster(TRI_V, TRI_F, "numba"), BVHCaster)
    with pytest.raises(ValueError, match="backend"):
        make_caster(TRI_V, TRI_F, "optix")
    with pytest.raises(ValueError, match="raycaster"):
        RenderConfig(raycaster="optix")


@needs_open3d
def test_a_sequence_rendered_with_numba_matches_embree():
    frames = {}
    for backend in ("embree", "numba"):
        cfg = SynthConfig(width=80, height=60, render=RenderConfig(raycaster=backend))
        frames[backend] = list(generate_sequence("office", 7, 3, cfg)[1])
    for a, b in zip(frames["embree"], frames["numba"]):
        assert np.allclose(a.depth_gt, b.depth_gt, atol=1e-5)
        assert np.array_equal(a.boundary_gt, b.boundary_gt) and np.array_equal(a.hole_cause, b.hole_cause)
        assert np.array_equal(a.depth > 0, b.depth > 0)
        assert np.abs(a.rgb.astype(int) - b.rgb).max() <= 3
        assert np.allclose(a.T_WC, b.T_WC)
