"""Room-boundary planes and their depth, on analytic box rooms."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion.geometry import (CEILING, FLOOR, WALL, Plane, back_project, depth_normals,
                                        first_boundary_depth, pixel_rays, room_planes)
from pdcmap.data.frame import Intrinsics

INTR = Intrinsics(fx=262.5, fy=262.5, cx=159.5, cy=119.5, width=320, height=240)


def camera_pose(position, yaw_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """Camera looking along world +x rotated by yaw about z, pitched down by pitch (z up)."""
    yaw, pitch = np.deg2rad(yaw_deg), np.deg2rad(pitch_deg)
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, down, forward], axis=1)
    T[:3, 3] = position
    return T


def box_room_depth(T_WC, lo=(-4.0, -3.0, 0.0), hi=(8.0, 3.0, 2.8), boxes=()):
    """Exact depth of an axis-aligned room (and solid boxes inside) by ray casting."""
    rays = pixel_rays(INTR, (INTR.height, INTR.width))
    d = rays @ T_WC[:3, :3].T
    c = T_WC[:3, 3]
    depth = np.full(d.shape[:2], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in range(3):
            for bound in (lo[axis], hi[axis]):
                t = (bound - c[axis]) / d[..., axis]
                depth = np.where((t > 0) & (t < depth), t, depth)
        for blo, bhi in boxes:  # slab test
            t0 = (np.asarray(blo) - c) / d
            t1 = (np.asarray(bhi) - c) / d
            near = np.minimum(t0, t1).max(axis=-1)
            far = np.maximum(t0, t1).min(axis=-1)
            hit = (near < far) & (near > 0)
            depth = np.where(hit & (near < depth), near, depth)
    return depth


def test_normals_of_a_tilted_plane_are_its_normal():
    T = camera_pose([0, 0, 1.2], 0, 30)
    depth = box_room_depth(T, lo=(-50, -50, 0), hi=(50, 50, 50))  # floor only below the horizon
    depth[~np.isfinite(depth) | (depth > 20)] = 0
    normals, defined = depth_normals(depth, INTR)
    world = normals[defined] @ T[:3, :3].T
    assert defined.mean() > 0.4
    assert np.allclose(world, [0, 0, 1], atol=1e-6)


def test_normals_are_undefined_across_depth_edges():
    depth = np.full((60, 80), 2.0)
    depth[:, 40:] = 4.0
    _, defined = depth_normals(depth, (100.0, 100.0, 39.5, 29.5))
    assert defined[2:-2, 2:37].all() and defined[2:-2, 43:-2].all()
    assert not defined[:, 38:42].any()


def test_room_planes_find_floor_ceiling_and_walls():
    T = camera_pose([0.5, -0.5, 1.3], 20, 10)
    depth = box_room_depth(T)
    planes = room_planes(depth, INTR, T)
    kinds = sorted(p.kind for p in planes)
    assert kinds.count(FLOOR) == 1 and kinds.count(CEILING) == 1 and kinds.count(WALL) >= 2
    floor = next(p for p in planes if p.kind == FLOOR)
    assert np.allclose(floor.normal, [0, 0, 1]) and floor.offset == pytest.approx(0.0, abs=1e-6)
    ceiling = next(p for p in planes if p.kind == CEILING)
    assert np.allclose(ceiling.normal, [0, 0, -1]) and ceiling.offset == pytest.approx(2.8, abs=1e-6)
    for p in planes:  # the camera is on every plane's positive side
        assert p.signed_distance(T[:3, 3]) > 0


def test_first_boundary_depth_recovers_the_hidden_room():
    T = camera_pose([0.5, -0.5, 1.3], 20, 10)
    truth = box_room_depth(T)
    raw = np.where(truth < 6.0, truth, 0.0)  # a range cut hides the far half of the room
    assert 0.2 < (raw == 0).mean() < 0.8
    planes = room_planes(raw, INTR, T)
    depth, index = first_boundary_depth(planes, INTR, T, raw.shape)
    hidden = raw == 0
    # every wall of the box but the far one (x = 8, never measured) is found
    found = np.isfinite(depth) & hidden
    assert found.mean() > 0.9 * hidden.mean()
    assert np.all(index[np.isfinite(depth)] >= 0)
    # an upper bound everywhere, exact where the plane that bounds the ray was seen
    assert np.all(depth[found] >= truth[found] - 1e-6)
    exact = found & (np.abs(depth - truth) < 1e-6)
    assert exact.sum() > 0.2 * found.sum()


def test_a_table_top_is_no_boundary_but_the_floor_below_it_is():
    T = camera_pose([0.0, 0.0, 1.4], 0, 35)
    table = ((1.2, -0.6, 0.0), (2.4, 0.6, 0.75))
    depth = box_room_depth(T, boxes=[table])
    planes = room_planes(depth, INTR, T)
    heights = sorted(-p.offset * p.normal[2] for p in planes if p.kind in (FLOOR, CEILING))
    assert heights[0] == pytest.approx(0.0, abs=1e-6)
    assert not any(abs(h - 0.75) < 0.05 for h in heights)  # the floor lies behind the table top


def test_too_few_measurements_give_no_planes():
    depth = np.zeros((240, 320))
    depth[:3, :3] = 2.0
    assert room_planes(depth, INTR, np.eye(4)) == []


def test_back_project_puts_points_on_their_rays():
    depth = np.full((4, 5), 2.0)
    depth[0, 0] = np.nan
    pts = back_project(depth, (2.0, 2.0, 2.0, 1.5))
    assert np.all(pts[0, 0] == 0)
    assert np.allclose(pts[1, 4], [2.0 * (4 - 2.0) / 2.0, 2.0 * (1 - 1.5) / 2.0, 2.0])


def test_plane_signed_distance():
    p = Plane(normal=np.array([0.0, 0.0, 1.0]), offset=-0.5, kind=FLOOR, support=10)
    assert p.signed_distance(np.array([[0, 0, 1.0], [1, 2, 0.0]])) == pytest.approx([0.5, -0.5])
