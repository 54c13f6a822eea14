"""Rendering: analytic depth, normals, boundaries, shadows, glass and projector shadows."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from pdcmap.data.frame import BOUNDARY_CREASE, BOUNDARY_OCCLUSION, Intrinsics
from pdcmap.data.render import Renderer, cube_directions, pixel_directions
from pdcmap.data.scenes import Material, box_room_scene
from pdcmap.data.trajectory import camera_pose

K = Intrinsics(fx=60.0, fy=60.0, cx=39.5, cy=29.5, width=80, height=60)
WALL = Material("wall", (0.8, 0.8, 0.8))
BOX = Material("box", (0.7, 0.3, 0.2))


def _world_points(out, T):
    d = pixel_directions(K).reshape(-1, 3) * out.depth.reshape(-1, 1)
    return (d @ T[:3, :3].T + T[:3, 3]).reshape(K.height, K.width, 3)


def test_pixel_directions_follow_the_integer_centre_convention():
    d = pixel_directions(K)
    assert d.shape == (60, 80, 3) and np.all(d[..., 2] == 1.0)
    assert d[0, 39, 0] < 0 < d[0, 40, 0]  # cx = 39.5 lies between columns 39 and 40
    assert np.isclose(d[29, 0, 1], -0.5 / 60) and np.isclose(d[0, 0, 0], -39.5 / 60)


def test_depth_matches_the_analytic_distance_to_walls_and_floor():
    scene = box_room_scene((4.0, 3.0, 2.5), material=WALL)
    T = camera_pose((1.0, 1.5, 1.2), yaw=0.0, pitch=-0.2)
    out = Renderer(scene).render(T, K)
    assert out.depth.dtype == np.float32 and np.all(out.depth > 0)
    p = _world_points(out, T)
    dirs_w = pixel_directions(K) @ T[:3, :3].T
    # Expected depth = parameter along the (z = 1) ray to the nearest of the six planes.
    ts = []
    for axis, lo, hi in ((0, 0.0, 4.0), (1, 0.0, 3.0), (2, 0.0, 2.5)):
        o = T[axis, 3]
        with np.errstate(divide="ignore"):
            t_lo = (lo - o) / dirs_w[..., axis]
            t_hi = (hi - o) / dirs_w[..., axis]
        ts += [np.where(t_lo > 0, t_lo, np.inf), np.where(t_hi > 0, t_hi, np.inf)]
    expected = np.min(np.stack(ts), axis=0)
    np.testing.assert_allclose(out.depth, expected, rtol=1e-5, atol=1e-5)
    # The far wall x = 4 is hit where expected, and far-wall pixels' points lie on it.
    on_far = np.isclose(p[..., 0], 4.0, atol=1e-4)
    assert on_far.sum() > 0.3 * on_far.size


def test_normals_are_unit_face_the_camera_and_match_the_planes():
    scene = box_room_scene((4.0, 3.0, 2.5), material=WALL)
    T = camera_pose((1.0, 1.2, 1.0), yaw=0.3, pitch=0.1)
    out = Renderer(scene).render(T, K)
    n = out.normals.reshape(-1, 3)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    rays = pixel_directions(K).reshape(-1, 3)
    assert np.all(np.einsum("ij,ij->i", n, rays) < 0)
    # World normals of the far wall (x = 4) point back along -x.
    p = _world_points(out, T).reshape(-1, 3)
    n_w = n @ T[:3, :3].T
    far = np.isclose(p[:, 0], 4.0, atol=1e-4)
    assert np.allclose(n_w[far], [-1, 0, 0], atol=1e-5)
    assert np.allclose(out.cos_incidence.reshape(-1), -np.einsum("ij,ij->i", n, rays / np.linalg.norm(rays, axis=1,
                                                                                                 keepdims=True)),
                       atol=1e-5)


def test_rays_go_through_pixel_centres_not_shifted_by_half_a_pixel():
    # Near plane for x_c < 0 and far plane for x_c > 0, split exactly at the optical axis.
    scene = box_room_scene((6.0, 4.0, 3.0), boxes=[((2.0, 2.5, 1.5), (0.2, 1.0, 3.0), BOX)], material=WALL)
    # Camera at y = 2 looking along +x: camera x (right) is world -y, so the box
    # (world y in [2, 3]) covers the left half of the image exactly up to the axis.
    T = camera_pose((0.5, 2.0, 1.5), yaw=0.0)
    out = Renderer(scene).render(T, K)
    row = out.depth[29]
    assert np.allclose(row[:40], 1.4, atol=1e-5)  # box face at x = 1.9
    assert np.allclose(row[40:60], 5.5, atol=1e-5)  # far wall at x = 6 (side walls beyond)


def test_occlusion_boundaries_trace_a_floating_box_silhouette():
    box_mat = Material("box", (0.7, 0.3, 0.2))
    scene = box_room_scene((6.0, 4.0, 3.0), boxes=[((3.0, 2.0, 1.5), (0.4, 0.8, 0.6), box_mat)], material=WALL)
    renderer = Renderer(scene)
    T = camera_pose((0.5, 2.0, 1.5), yaw=0.0)
    out = renderer.render(T, K)
    box_id = scene.material_index("box")
    mask = out.material == box_id
    assert mask.sum() > 50
    ring = mask & ~ndimage.binary_erosion(mask)
    occ = out.boundary == BOUNDARY_OCCLUSION
    assert np.array_equal(occ, ring)
    # The box's front face is fronto-parallel: its silhouette is the projected rectangle.
    z = 3.0 - 0.2 - 0.5
    u = K.cx + K.fx * np.array([-0.4, 0.4]) / z
    v = K.cy + K.fy * np.array([-0.3, 0.3]) / z
    cols = np.flatnonzero(mask.any(axis=0))
    rows = np.flatnonzero(mask.any(axis=1))
    assert np.ceil(u[0]) == cols[0] and np.floor(u[1]) == cols[-1]
    assert np.ceil(v[0]) == rows[0] and np.floor(v[1]) == rows[-1]
    # Room corners are creases, not occlusions.
    assert (out.boundary == BOUNDARY_CREASE).sum() > 0
    assert not (occ & ~mask).any()


def test_lights_cast_shadows_and_shading_varies():
    box_mat = Material("box", (0.7, 0.7, 0.7))
    scene = box_room_scene((5.0, 3.0, 2.6), boxes=[((2.5, 1.5, 1.5), (0.8, 0.8, 0.1), box_mat)], material=WALL)
    renderer = Renderer(scene)
    T = camera_pose((0.4, 1.5, 2.0), yaw=0.0, pitch=-0.75)
    out = renderer.render(T, K)
    p = _world_points(out, T)
    lum = out.rgb.astype(float).mean(axis=2)
    floor = np.isclose(p[..., 2], 0.0, atol=1e-4)
    under = floor & (np.abs(p[..., 0] - 2.5) < 0.25) & (np.abs(p[..., 1] - 1.5) < 0.25)
    beside = floor & (np.abs(p[..., 0] - 4.0) < 0.25) & (np.abs(p[..., 1] - 1.5) < 0.25)
    assert under.sum() > 3 and beside.sum() > 3
    # Unshadowed, the floor under the light would be the brightest; the plate shades it.
    assert lum[under].mean() < 0.7 * lum[beside].mean()
    unshadowed = Renderer(scene, type(renderer.config)(shadows=False)).render(T, K)
    lum2 = unshadowed.rgb.astype(float).mean(axis=2)
    assert lum2[under].mean() > lum2[beside].mean()


def test_glass_pane_is_seen_and_seen_through():
    glass = Material("glass", (0.8, 0.9, 0.9), transparent=True, specular=True, opacity=0.1)
    scene = box_room_scene((6.0, 4.0, 3.0), boxes=[((2.0, 2.0, 1.5), (0.01, 3.0, 2.5), glass)], material=WALL)
    T = camera_pose((0.5, 2.0, 1.5), yaw=0.0)
    out = Renderer(scene).render(T, K)
    pane = out.material == scene.material_index("glass")
    assert pane.mean() > 0.5
    np.testing.assert_allclose(out.depth[pane], 2.0 - 0.005 - 0.5, atol=1e-4)
    # Behind the pane: exactly what the room shows without it.
    empty = Renderer(box_room_scene((6.0, 4.0, 3.0), material=WALL)).render(T, K)
    np.testing.assert_allclose(out.depth_behind[pane], empty.depth[pane], atol=1e-3)
    assert np.all(out.depth_behind[~pane] == 0)
    # Its colour is mostly what lies behind.
    diff_glass = np.abs(out.rgb[pane].astype(float) - empty.rgb[pane]).mean()
    assert diff_glass < 40


def test_projector_shadow_lies_beside_a_box_with_the_disparity_width():
    scene = box_room_scene((6.0, 4.0, 3.0), boxes=[((2.0, 2.0, 1.5), (0.1, 0.6, 0.6), BOX)], material=WALL)
    renderer = Renderer(scene)
    T = camera_pose((0.5, 2.0, 1.5), yaw=0.0)
    out = renderer.render(T, K)
    shadow = renderer.projector_shadow(T, K, out.depth, offset=(0.075, 0.0, 0.0))
    assert not (shadow & (out.material == scene.material_index("box"))).any()
    # Same answer as casting a ray for every pixel (offset off the x axis bypasses the scan).
    full = renderer.projector_shadow(T, K, out.depth, offset=(0.075, 1e-12, 0.0))
    assert np.array_equal(shadow, full)
    # Width on the wall: fx * b * (1/z_box - 1/z_wall) pixels, left of the box.
    z_box, z_wall = 1.45, 5.5
    width = K.fx * 0.075 * (1 / z_box - 1 / z_wall)
    row = shadow[29]
    cols = np.flatnonzero(row)
    box_cols = np.flatnonzero(out.material[29] == scene.material_index("box"))
    assert len(cols) > 0 and cols.max() < box_cols.min()
    assert abs(len(cols) - width) <= 1.5


def test_cube_directions_are_unit_and_cover_all_faces():
    d = cube_directions(8)
    assert d.shape == (6, 8, 8, 3)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0)
    dominant = np.argmax(np.abs(d), axis=-1)
    for face in range(6):
        assert np.all(dominant[face] == face // 2)
        assert np.all(np.sign(d[face][..., face // 2]) == (-1 if face % 2 else 1))


@pytest.mark.parametrize("family", ["kitchen", "apartment"])
def test_rendered_procedural_scene_is_complete_and_plausible(family):
    from pdcmap.data.synth import SynthConfig, _prepare

    cfg = SynthConfig(width=64, height=48)
    scene, traj = _prepare(family, 1, 20, cfg)
    out = Renderer(scene).render(traj.poses[10], cfg.intrinsics)
    assert (out.depth > 0).all()  # closed rooms: every ray hits something
    assert out.rgb.dtype == np.uint8 and out.rgb.std() > 5
    assert set(np.unique(out.boundary)) <= {0, 1, 2}
    assert (out.material >= 0).all() and out.triangle.min() >= 0
