"""Map outputs (mesh, cross-section, save/load, OctoMap) on a real integrated map.

The scene is analytic: a camera in the middle of a closed 4 x 3 x 2.4 m room, turning
on the spot, looking at the walls and at a box standing on the floor; depth is
ray-cast exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

occupancy_map = pytest.importorskip("pdcmap.mapping.occupancy_map")
from pdcmap.mapping import MapConfig  # noqa: E402
from pdcmap.mapping.cross_section import FREE_RGB, UNKNOWN_RGB, cross_section  # noqa: E402
from pdcmap.mapping.mesh import mesh_map  # noqa: E402
from pdcmap.mapping.occupancy_map import load_map, save_map  # noqa: E402
from pdcmap.mapping.octomap_export import export_octomap  # noqa: E402

ROOM_LO = np.array([-2.0, -1.5, 0.0])
ROOM_HI = np.array([2.0, 1.5, 2.4])
BOX_LO = np.array([0.8, -0.4, 0.0])
BOX_HI = np.array([1.4, 0.4, 0.7])
CAMERA = np.array([-0.3, 0.1, 1.2])
INTRINSICS = (48.0, 48.0, 39.5, 29.5)  # fx, fy, cx, cy for 80 x 60 pixels
SHAPE = (60, 80)
VOXEL = 0.04


def camera_pose(yaw: float, pitch: float = -0.25) -> np.ndarray:
    """Camera-to-world pose (OpenCV axes: x right, y down, z forward) at CAMERA."""
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, down, forward], axis=1)
    T[:3, 3] = CAMERA
    return T


def render_depth(T_WC: np.ndarray) -> np.ndarray:
    """Exact z-depth (m) of the room and the box, (H, W) float32."""
    fx, fy, cx, cy = INTRINSICS
    v, u = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(np.float64)
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1) @ T_WC[:3, :3].T
    origin = T_WC[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        # Inside the room: the nearest wall ahead along each axis.
        t_room = np.where(rays > 0, (ROOM_HI - origin) / rays, (ROOM_LO - origin) / rays)
        t_room = np.where(np.isfinite(t_room), t_room, np.inf).min(axis=-1)
        t1, t2 = (BOX_LO - origin) / rays, (BOX_HI - origin) / rays
        enter = np.nanmax(np.minimum(t1, t2), axis=-1)
        leave = np.nanmin(np.maximum(t1, t2), axis=-1)
    t_box = np.where((enter <= leave) & (enter > 0), enter, np.inf)
    # Rays are scaled to z = 1 in the camera frame, so t is the z-depth.
    return np.minimum(t_room, t_box).astype(np.float32)


def surface_distance(points: np.ndarray) -> np.ndarray:
    """Distance (m) from points to the nearest room wall or box face."""
    to_walls = np.minimum(points - ROOM_LO, ROOM_HI - points).min(axis=1)
    q = np.maximum(BOX_LO - points, points - BOX_HI)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    to_box = np.where(outside > 0, outside, -q.max(axis=1))
    return np.minimum(np.abs(to_walls), np.abs(to_box))


@pytest.fixture(scope="module")
def room_map():
    m = occupancy_map.OccupancyMap(MapConfig(voxel_size=VOXEL, map_size=6.0))
    for yaw in np.linspace(0.0, 2 * np.pi, 12, endpoint=False):
        for pitch in (-0.45, 0.1):
            T = camera_pose(yaw, pitch)
            m.integrate(render_depth(T), T, INTRINSICS)
    return m


def test_mesh_lies_on_the_true_surfaces(room_map):
    vertices, faces = mesh_map(room_map, chunk_voxels=48)
    assert len(faces) > 1000
    # Every triangle lies in one cube: no edge longer than the cube's diagonal.
    edges = np.linalg.norm(vertices[faces] - vertices[faces[:, [1, 2, 0]]], axis=2)
    assert edges.max() <= np.sqrt(3) * VOXEL + 1e-9
    # Chunks stitch exactly: one big chunk gives the same vertices and faces.
    one_v, one_f = mesh_map(room_map, chunk_voxels=1024)
    assert one_v.shape == vertices.shape and one_f.shape == faces.shape

    def rows(a):
        a = np.round(a, 9)
        return a[np.lexsort(a.T[::-1])]

    np.testing.assert_array_equal(rows(one_v), rows(vertices))
    method_v, method_f = room_map.mesh()
    assert method_v.shape == vertices.shape and method_f.shape == faces.shape
    np.testing.assert_array_equal(rows(one_v[one_f].mean(axis=1)), rows(vertices[faces].mean(axis=1)))
    distance = surface_distance(vertices)
    assert np.median(distance) < 0.5 * VOXEL
    assert np.quantile(distance, 0.95) < 2 * VOXEL
    # Walls are meshed on all four sides and the box top is there.
    for axis, value in ((0, ROOM_LO[0]), (0, ROOM_HI[0]), (1, ROOM_LO[1]), (1, ROOM_HI[1])):
        assert np.sum(np.abs(vertices[:, axis] - value) < VOXEL) > 50
    on_box_top = (np.abs(vertices[:, 2] - BOX_HI[2]) < VOXEL) & np.all(
        (vertices[:, :2] > BOX_LO[:2]) & (vertices[:, :2] < BOX_HI[:2]), axis=1)
    assert on_box_top.sum() > 10
    # Every face's cube has 8 observed corners (voxel centres around the face).
    centre = room_map.origin + (np.floor((vertices[faces].mean(axis=1) - room_map.origin) / VOXEL - 0.5) + 0.5) * VOXEL
    for corner in np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(-1, 3):
        assert room_map.observed(centre + corner * VOXEL).all()


def test_cross_section_shows_free_room_and_unknown_outside(room_map):
    cs = cross_section(room_map, "z", 1.0, extent=(-2.6, 2.6, -2.0, 2.0))
    rgb, extent = room_map.cross_section("z", 1.0, extent=(-2.6, 2.6, -2.0, 2.0))
    np.testing.assert_array_equal(rgb, cs.rgb)
    centres = cs.pixel_centres()
    inside = np.all((centres[..., :2] > ROOM_LO[:2] + 0.25) & (centres[..., :2] < ROOM_HI[:2] - 0.25), axis=-1)
    assert np.mean(np.all(cs.rgb[inside] == FREE_RGB, axis=-1)) > 0.95
    outside = np.any((centres[..., :2] < ROOM_LO[:2] - 0.3) | (centres[..., :2] > ROOM_HI[:2] + 0.3), axis=-1)
    assert np.all(np.all(cs.rgb[outside] == UNKNOWN_RGB, axis=-1))
    # The walls are occupied (red channel dominant) just behind their surfaces.
    wall = (np.abs(centres[..., 0] - (ROOM_HI[0] + 0.01)) < 0.021) & (np.abs(centres[..., 1]) < 1.0)
    assert wall.any() and np.mean(cs.rgb[wall][:, 0] > cs.rgb[wall][:, 2]) > 0.9
    # Low slice through the box: the inside of the box is not free.
    low = cross_section(room_map, "z", 0.35, extent=(-2.6, 2.6, -2.0, 2.0))
    c = low.pixel_centres()
    in_box = np.all((c[..., :2] > BOX_LO[:2] + 0.12) & (c[..., :2] < BOX_HI[:2] - 0.12), axis=-1)
    assert in_box.any() and not np.any(np.all(low.rgb[in_box] == FREE_RGB, axis=-1))


def test_save_load_round_trip_is_exact(room_map, tmp_path):
    path = save_map(room_map, tmp_path / "room.pdcmap")
    loaded = load_map(path)
    assert type(loaded) is type(room_map)
    a, b = room_map.state_dict(), loaded.state_dict()
    assert set(a) == set(b)
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key], equal_nan=True), key
        else:
            assert a[key] == b[key], key
    points = np.random.default_rng(0).uniform(ROOM_LO - 0.3, ROOM_HI + 0.3, size=(4000, 3))
    np.testing.assert_array_equal(loaded.log_odds(points), room_map.log_odds(points))
    np.testing.assert_array_equal(loaded.observed(points), room_map.observed(points))
    assert save_map(loaded, tmp_path / "again.pdcmap").read_bytes() == path.read_bytes()
    # The OccupancyMap methods delegate to the same functions.
    method_path = room_map.save(tmp_path / "method.pdcmap")
    assert method_path.read_bytes() == path.read_bytes()
    assert type(room_map).load(method_path).state_dict().keys() == a.keys()


def test_octomap_export_agrees_with_the_map(room_map, tmp_path):
    pyoctomap = pytest.importorskip("pyoctomap")
    placement = export_octomap(room_map, tmp_path / "room.bt")
    room_map.export_octomap(tmp_path / "method.bt")
    assert (tmp_path / "method.bt").read_bytes() == (tmp_path / "room.bt").read_bytes()
    np.testing.assert_array_equal(placement.shift_m, 0.0)  # default origin: exact placement
    tree = pyoctomap.OcTree(1.0)
    assert tree.readBinary(str(tmp_path / "room.bt")) and tree.size() == placement.n_nodes
    rng = np.random.default_rng(1)
    # Voxel centres, so no point sits on a cell boundary.
    index = rng.integers(0, room_map.size_voxels, size=(6000, 3))
    points = room_map.origin + (index + 0.5) * VOXEL
    points = points[np.all((points > ROOM_LO - 0.5) & (points < ROOM_HI + 0.5), axis=1)]
    expected = np.where(room_map.observed(points), np.where(room_map.log_odds(points) > 0, 2, 1), 0)
    got = np.zeros(len(points), int)
    for i, p in enumerate(points):
        node = tree.search(p)
        if node is not None:
            got[i] = 2 if tree.isNodeOccupied(node) else 1
    assert {0, 1, 2} <= set(expected.tolist())
    np.testing.assert_array_equal(got, expected)


class _LeavesOnly:
    """The map seen through the generic interface (``leaves()``, no ``occupied_leaves``)."""

    def __init__(self, m):
        self._m = m
        self.voxel_size, self.origin, self.size_voxels = m.voxel_size, m.origin, m.size_voxels

    def leaves(self):
        return self._m.leaves()

    def dense_grid(self, lo=None, hi=None):
        return self._m.dense_grid(lo, hi)

    def observed_bounds(self):
        return self._m.observed_bounds()


def test_mesh_from_occupied_leaves_equals_mesh_from_all_leaves(room_map):
    occ = room_map.occupied_leaves()
    assert len(occ) and occ.observed.all() and (occ.log_odds > 0).all()
    every = room_map.leaves(merge=False)
    keep = every.observed & (every.log_odds > 0)
    assert len(occ) == int(keep.sum())
    for chunk in (128, 24):  # one chunk, and many chunks with shared borders
        v1, f1 = mesh_map(room_map, chunk_voxels=chunk)
        v2, f2 = mesh_map(_LeavesOnly(room_map), chunk_voxels=chunk)
        assert len(f1) > 100
        np.testing.assert_array_equal(v1, v2)
        np.testing.assert_array_equal(f1, f2)
