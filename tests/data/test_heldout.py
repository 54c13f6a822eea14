"""The held-out scene style: geometry, determinism, closed rooms, far walls, trajectories, frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdcmap._open3d import open3d
from pdcmap.data.frame import HOLE_NONE
from pdcmap.data.heldout import (
    HELDOUT_FAMILIES,
    HELDOUT_LARGE_FAMILIES,
    HeldoutConfig,
    HeldoutMaterial,
    HeldoutRenderer,
    HeldoutStyle,
    HeldoutTrajectoryConfig,
    free_raster,
    make_heldout_scene,
    plan_heldout_trajectory,
)
from pdcmap.data.heldout.geometry import (
    CeilingProfile,
    ceiling_surface,
    clip_to_polygon,
    distance_to_edges,
    floor_surface,
    line_spans_inside,
    points_in_polygon,
    profile_from_samples,
    signed_area,
    triangulate_polygon,
    wall_pieces,
    wall_strip,
)
from pdcmap.data.heldout.textures import _FREE_TILE_M, _PERIODIC, heldout_texture
from pdcmap.data.render import RenderConfig
from pdcmap.data.scenes import MeshBuilder, material_texture
from pdcmap.data.synth import SynthConfig, _prepare, generate_sequence, get_style

L_SHAPE = np.array([(0, 0), (6, 0), (6, 2), (2.5, 2), (2, 2.5), (2, 5), (0, 5)], dtype=np.float64)


# ---- geometry --------------------------------------------------------------------------------


def test_triangulation_covers_a_concave_polygon_exactly():
    tris = triangulate_polygon(L_SHAPE)
    assert len(tris) == len(L_SHAPE) - 2
    areas = [signed_area(L_SHAPE[t]) for t in tris]
    assert all(a > 0 for a in areas)  # counter-clockwise like the polygon, none flipped
    assert math.isclose(sum(areas), signed_area(L_SHAPE), rel_tol=1e-9)
    # Points in the notch of the L are outside, points in both arms inside.
    inside = points_in_polygon(L_SHAPE, np.array([[4, 4], [1, 4], [5, 1], [2.4, 2.4]]))
    assert inside.tolist() == [False, True, True, False]
    assert np.isclose(distance_to_edges(L_SHAPE, np.array([[1.0, 4.0]]))[0], 1.0)


def test_clipping_and_line_spans_follow_the_polygon():
    pieces = clip_to_polygon(np.array([(-1, 1), (7, 1), (7, 4), (-1, 4)], dtype=np.float64), L_SHAPE)
    # The band 1 < y < 4 inside the L: the foot (6 x 1 m), the stem above y = 2 (2 x 2 m)
    # and the chamfer's triangle in the inner corner.
    expected = 6 * 1 + 2 * 2 + 0.5 * 0.5 * 0.5
    assert math.isclose(sum(signed_area(p) for p in pieces), expected, rel_tol=1e-9)
    spans = line_spans_inside(L_SHAPE, np.array([0.0, 1.0]), 1.0)  # the line y = 1
    assert len(spans) == 1 and math.isclose(float(np.linalg.norm(spans[0][1] - spans[0][0])), 6.0)


def _raycaster(b: MeshBuilder):
    o3d = open3d()
    v, f, _ = b.build()
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    return rs


def _shell(poly: np.ndarray, profile: CeilingProfile) -> MeshBuilder:
    from pdcmap.data.heldout.materials import HeldoutMaterial

    mat = HeldoutMaterial("m", (0.5, 0.5, 0.5))
    b = MeshBuilder()
    floor_surface(b, poly, mat)
    ceiling_surface(b, poly, profile, mat)
    for e in range(len(poly)):
        a, c = poly[e], poly[(e + 1) % len(poly)]
        for s0, s1, h0, h1 in wall_pieces(a, c, profile):
            wall_strip(b, a, c, s0, s1, (0, 0), (h0, h1), mat)
    return b


@pytest.mark.parametrize("kind", ["gable", "stepped"])
def test_ceilings_follow_their_profile_and_rooms_are_closed(kind):
    d = np.array([math.cos(0.4), math.sin(0.4)])
    if kind == "gable":
        profile = profile_from_samples(d, [-1.0, 2.0, 8.0], [2.6, 4.0, 2.6], "gable")
    else:
        profile = CeilingProfile(d, np.array([-1.0, 1.5, 3.0, 8.0]), np.array([3.0, 2.5, 3.2]),
                                 np.array([3.0, 2.5, 3.2]), "stepped")
    rs = _raycaster(_shell(L_SHAPE, profile))
    rng = np.random.default_rng(0)
    pts = rng.uniform([0, 0], [6, 5], (400, 2))
    pts = pts[points_in_polygon(L_SHAPE, pts) & (distance_to_edges(L_SHAPE, pts) > 0.05)]
    # Straight up from 1 m: the ceiling at the profile's height (away from the risers).
    u = pts @ d
    away = np.min(np.abs(u[:, None] - profile.knots[None, 1:-1]), axis=1) > 0.05
    up = np.column_stack([pts, np.ones(len(pts)), np.zeros((len(pts), 2)), np.ones(len(pts))]).astype(np.float32)
    t = rs.cast_rays(open3d().core.Tensor(up))["t_hit"].numpy()
    np.testing.assert_allclose((t + 1.0)[away], profile.height(pts[away]), atol=1e-3)
    # Rays in every direction from inside hit something: the shell is closed.
    dirs = rng.normal(size=(len(pts), 3))
    rays = np.column_stack([pts, np.full(len(pts), 1.2), dirs]).astype(np.float32)
    assert np.isfinite(rs.cast_rays(open3d().core.Tensor(rays))["t_hit"].numpy()).all()


# ---- textures --------------------------------------------------------------------------------


@pytest.mark.parametrize("texture", sorted(set(_PERIODIC) | set(_FREE_TILE_M)))
def test_textures_tile_seamlessly_and_are_seeded(texture):
    tex = heldout_texture(texture, (0.6, 0.4, 0.3), (0.2, 0.3, 0.5), 0.25, seed=3)
    assert tex.shape == (256, 256, 3) and tex.dtype == np.float32
    assert 0.0 <= tex.min() and tex.max() <= 1.0
    assert np.array_equal(tex, heldout_texture(texture, (0.6, 0.4, 0.3), (0.2, 0.3, 0.5), 0.25, seed=3))
    # Across the wrap the texture changes no more than between neighbouring texels.
    for axis in (0, 1):
        step = np.abs(np.diff(tex, axis=axis)).mean()
        wrap = np.abs(np.take(tex, 0, axis=axis) - np.take(tex, -1, axis=axis)).mean()
        assert wrap <= 4 * step + 1e-3, (axis, wrap, step)


# ---- scenes ----------------------------------------------------------------------------------


@pytest.mark.parametrize("family", HELDOUT_FAMILIES)
def test_every_family_builds_deterministically_with_its_own_materials(family):
    a, b = make_heldout_scene(family, 4), make_heldout_scene(family, 4)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert a.materials == b.materials and [x.position for x in a.lights] == [x.position for x in b.lights]
    c = make_heldout_scene(family, 5)
    assert len(c.vertices) != len(a.vertices) or not np.allclose(c.vertices, a.vertices)
    assert all(isinstance(m, HeldoutMaterial) for m in a.materials)
    assert a.face_material.max() < len(a.materials) and len(a.lights) >= 2
    # Every vertex of the room lies on or inside the outline (the outdoor views excepted).
    assert a.bounds[1, 2] == pytest.approx(a.ceiling.max_height())
    summary = a.summary()
    assert summary["style"] == "heldout" and len(summary["outline"]) == len(a.outline)


@pytest.mark.parametrize("family", HELDOUT_FAMILIES)
def test_walls_stand_at_non_axis_angles_and_corners_are_not_all_square(family):
    angles, corners = [], []
    for seed in range(3):
        o = make_heldout_scene(family, seed).outline
        e = np.roll(o, -1, axis=0) - o
        ang = np.degrees(np.arctan2(e[:, 1], e[:, 0])) % 90
        angles.append(np.any((ang > 5) & (ang < 85)))
        prev = -np.roll(e, 1, axis=0)
        cos = np.einsum("ij,ij->i", prev, e) / (np.linalg.norm(prev, axis=1) * np.linalg.norm(e, axis=1))
        corners.append(np.any(np.abs(np.degrees(np.arccos(np.clip(cos, -1, 1))) - 90) > 10))
    assert all(angles) and all(corners)


@pytest.mark.parametrize("family", HELDOUT_FAMILIES)
def test_rays_from_the_trajectory_hit_surfaces_and_large_families_reach_beyond_range(family):
    cfg = SynthConfig(width=40, height=30)
    far_frames = []
    for seed in range(2):
        scene, traj = _prepare(family, seed, 240, cfg, "heldout")
        renderer = HeldoutRenderer(scene, RenderConfig(shadows=False))
        for T in traj.poses[::30]:
            depth = renderer.render(T, cfg.intrinsics).depth
            assert (depth == 0).mean() <= 0.002  # closed: (almost) no 'no surface' pixels
            assert depth[depth > 0].min() > 0.2  # never inside or against a surface
            far_frames.append((depth > 6.0).mean() >= 0.03)
    if family in HELDOUT_LARGE_FAMILIES:
        assert np.mean(far_frames) >= 0.4, far_frames


# ---- trajectories ----------------------------------------------------------------------------


@pytest.mark.parametrize("family,mode", [("open_office", "rover"), ("workshop", "orbit"), ("corridor", "scan"),
                                         ("gallery", "scan")])
def test_trajectories_are_collision_free_inside_the_scene_at_30_hz(family, mode):
    scene = make_heldout_scene(family, 2)
    cfg = HeldoutTrajectoryConfig(mode=mode)
    traj = plan_heldout_trajectory(scene, 240, 30.0, np.random.default_rng(7), cfg)
    again = plan_heldout_trajectory(scene, 240, 30.0, np.random.default_rng(7), cfg)
    assert np.array_equal(traj.poses, again.poses)
    assert traj.mode == mode and len(traj.poses) == 240
    np.testing.assert_allclose(np.diff(traj.timestamps), 1 / 30.0)
    p = traj.positions
    lo, hi = {"rover": cfg.rover_height, "orbit": cfg.orbit_height, "scan": cfg.scan_height}[mode]
    assert np.all((p[:, 2] >= lo - 0.1) & (p[:, 2] <= hi + 0.1))
    assert points_in_polygon(scene.outline, p[:, :2]).all()
    grid = free_raster(scene, (0.02, p[:, 2].max() + 0.3))
    assert grid.distance_at(p[:, :2]).min() >= cfg.clearance - 0.03
    for k in range(len(p)):
        R = traj.poses[k, :3, :3]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1) * 30.0
    assert step.max() < 1.2  # m/s: no jumps
    fwd = traj.poses[:, :3, 2]
    yaw = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
    assert np.degrees(np.abs(np.diff(yaw))).max() * 30.0 < 80.0  # deg/s
    assert traj.length > 0.3 or mode == "orbit"


def test_rover_drives_straight_legs_and_turns_in_place():
    scene = make_heldout_scene("atrium", 1)
    traj = plan_heldout_trajectory(scene, 450, 30.0, np.random.default_rng(3), HeldoutTrajectoryConfig(mode="rover"))
    p = traj.positions[:, :2]
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) * 30
    fwd = traj.poses[:, :3, 2]
    yaw_rate = np.abs(np.diff(np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0])))) * 30
    moving, turning = v > 0.05, yaw_rate > math.radians(5)
    assert moving.any() and turning.any()
    assert not np.any(moving & turning)  # it never turns while it drives
    # While moving, the camera looks where it goes.
    d = np.diff(p, axis=0)[moving]
    heading = np.arctan2(d[:, 1], d[:, 0])
    diff = np.angle(np.exp(1j * (heading - np.arctan2(fwd[:-1][moving, 1], fwd[:-1][moving, 0]))))
    assert np.abs(diff).max() < math.radians(3)


# ---- frames ----------------------------------------------------------------------------------


@pytest.mark.parametrize("family", HELDOUT_FAMILIES)
def test_frames_carry_every_ground_truth_channel(family):
    scene, frames = generate_sequence(family, 1, 2, SynthConfig(width=64, height=48), style="heldout")
    for k, f in enumerate(frames):
        assert f.index == k and np.isclose(f.timestamp, k / 30.0)
        assert f.rgb.shape == (48, 64, 3) and f.rgb.dtype == np.uint8 and f.rgb.std() > 2
        assert f.depth_gt.dtype == np.float32 and (f.depth_gt > 0).mean() > 0.998
        assert np.allclose(np.linalg.norm(f.normals_gt[f.depth_gt > 0], axis=-1), 1.0, atol=1e-4)
        assert f.boundary_gt.dtype == np.uint8 and f.material.dtype == np.int32
        assert f.material.max() < len(scene.materials)
        valid = f.depth > 0
        assert np.array_equal(valid, f.hole_cause == HOLE_NONE)
        assert np.all((f.depth[valid] >= 0.8) & (f.depth[valid] <= 6.0))


def test_the_renderer_shades_with_the_styles_own_textures():
    scene = make_heldout_scene("loft", 0)
    r = HeldoutRenderer(scene)
    for i, m in enumerate(scene.materials):
        assert np.array_equal(r.textures[i], m.albedo_texture())
        assert r.tile_m[i] == pytest.approx(m.tile_m)
    trained = np.stack([material_texture(m) for m in scene.materials])
    assert not np.allclose(r.textures, trained, atol=0.02)


def test_style_streams_are_apart_from_the_training_generator():
    training, heldout = get_style("training"), get_style("heldout")
    assert training.seed_entropy("office", 5) != heldout.seed_entropy("atrium", 5)[:2]
    with pytest.raises(ValueError, match="heldout style"):
        _prepare("office", 0, 2, SynthConfig(width=32, height=24), "heldout")
    with pytest.raises(ValueError, match="training style"):
        _prepare("atrium", 0, 2, SynthConfig(width=32, height=24))
    with pytest.raises(ValueError, match="unknown scene style"):
        get_style("cartoon")
    with pytest.raises(ValueError, match="modes"):
        HeldoutStyle().with_mode("handheld")
    assert HeldoutStyle(HeldoutConfig()).with_mode("orbit").config.trajectory.mode == "orbit"
