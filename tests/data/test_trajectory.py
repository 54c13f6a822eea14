"""Camera trajectories: collision-free with clearance, smooth, seeded, at the right heights."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdcmap._open3d import open3d
from pdcmap.data.scenes import Material, box_room_scene, make_scene
from pdcmap.data.trajectory import (
    TrajectoryConfig,
    camera_pose,
    camera_rotation,
    free_space_grid,
    plan_trajectory,
)


def _mesh_distance(scene, points):
    o3d = open3d()
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)), o3d.core.Tensor(scene.faces.astype(np.uint32)))
    return rs.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy()


def test_camera_rotation_axes():
    R = camera_rotation(0.0)
    assert np.allclose(R[:, 2], [1, 0, 0])  # optical axis along +x
    assert np.allclose(R[:, 1], [0, 0, -1])  # image down = world down
    assert np.allclose(R[:, 0], [0, -1, 0])
    assert np.allclose(camera_rotation(math.pi / 2)[:, 2], [0, 1, 0])
    assert camera_rotation(0.0, pitch=0.3)[2, 2] > 0  # positive pitch looks up
    R = camera_rotation(0.4, -0.2, 0.1)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)


def test_free_space_grid_blocks_obstacles_and_outside():
    box = Material("box", (0.5, 0.5, 0.5))
    scene = box_room_scene((4.0, 3.0, 2.5), boxes=[((2.0, 1.5, 0.4), (0.8, 0.6, 0.8), box)])
    grid = free_space_grid(scene, (0.02, 1.0), 0.05)
    centres = lambda pts: grid.free[tuple(grid.cell(np.array(pts)).T)]  # noqa: E731
    assert np.all(centres([[1.0, 1.0], [3.5, 2.5]]))
    assert not np.any(centres([[2.0, 1.5], [2.35, 1.75], [1.65, 1.25]]))  # inside the box footprint
    assert not grid.free[0].any() and not grid.free[-1].any()  # outside the room
    # Conservative distance: never more than the true distance to the box or walls.
    d = grid.distance_at(np.array([[1.0, 1.5]]))[0]
    assert 0.5 <= d <= 0.6 + 1e-9
    # A band above the box ignores it.
    assert free_space_grid(scene, (1.0, 2.0), 0.05).free[tuple(grid.cell(np.array([[2.0, 1.5]]))[0])]


@pytest.mark.parametrize("family,mode", [("bedroom", "handheld"), ("apartment", "robot"), ("hall", "handheld"),
                                         ("kitchen", "robot")])
def test_walks_keep_clearance_and_are_smooth(family, mode):
    scene = make_scene(family, 4)
    cfg = TrajectoryConfig(mode=mode, clearance=0.3)
    traj = plan_trajectory(scene, 240, 30.0, np.random.default_rng(9), cfg)
    P = traj.positions
    assert traj.poses.shape == (240, 4, 4) and traj.mode == mode
    lo, hi = (cfg.robot_height if mode == "robot" else cfg.handheld_height)
    assert lo - 0.02 <= P[:, 2].min() and P[:, 2].max() <= hi + 0.02
    # Inside the walkable floor, and at least the clearance from every surface.
    grid = free_space_grid(scene, (0.02, 2.0), 0.05)
    assert grid.free[tuple(grid.cell(P[:, :2]).T)].all()
    assert _mesh_distance(scene, P).min() >= cfg.clearance - 0.03
    # Smooth: bounded speed, acceleration and yaw rate; it actually moves.
    v = np.linalg.norm(np.diff(P, axis=0), axis=1) * 30.0
    assert v.max() < 1.0 and traj.length > 1.0
    assert np.abs(np.diff(v)).max() * 30.0 < 3.0
    fwd = traj.poses[:, :3, 2]
    yaw = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
    assert np.degrees(np.abs(np.diff(yaw))).max() * 30.0 < 120.0
    for T in traj.poses[::40]:
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.allclose(np.diff(traj.timestamps), 1 / 30.0)


def test_walks_are_deterministic_given_the_generator():
    scene = make_scene("living_room", 1)
    a = plan_trajectory(scene, 60, 30.0, np.random.default_rng(3))
    b = plan_trajectory(scene, 60, 30.0, np.random.default_rng(3))
    c = plan_trajectory(scene, 60, 30.0, np.random.default_rng(4))
    assert np.array_equal(a.poses, b.poses)
    assert not np.allclose(a.poses, c.poses)


def test_no_free_space_is_an_error():
    scene = box_room_scene((1.0, 1.0, 2.5))
    with pytest.raises(ValueError, match="no free space"):
        plan_trajectory(scene, 10, 30.0, np.random.default_rng(0), TrajectoryConfig(clearance=0.6))
    with pytest.raises(ValueError, match="mode"):
        plan_trajectory(make_scene("bedroom", 0), 10, 30.0, np.random.default_rng(0), TrajectoryConfig(mode="drone"))


def test_camera_pose_places_the_camera():
    T = camera_pose((1.0, 2.0, 0.5), 0.2)
    assert np.allclose(T[:3, 3], [1.0, 2.0, 0.5]) and np.allclose(T[3], [0, 0, 0, 1])
