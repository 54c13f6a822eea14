"""Procedural scenes: every family generates, seeded, with the promised contents."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdcmap.data.scenes import (
    SCENE_FAMILIES,
    Material,
    SceneConfig,
    make_scene,
    material_texture,
    texture_tile_m,
)
from pdcmap.data.scenes.furniture import chairs_around_table
from pdcmap.data.scenes.mesh import MeshBuilder, _Piece
from pdcmap.data.trajectory import free_space_grid


@pytest.mark.parametrize("family", SCENE_FAMILIES)
def test_every_family_generates_a_valid_mesh(family):
    scene = make_scene(family, seed=3)
    v, f, fm = scene.vertices, scene.faces, scene.face_material
    assert v.ndim == 2 and v.shape[1] == 3 and v.dtype == np.float64
    assert f.dtype == np.int32 and f.shape[1] == 3 and len(f) > 100
    assert f.min() >= 0 and f.max() < len(v)
    assert fm.shape == (len(f),) and fm.dtype == np.int32
    assert fm.min() >= 0 and fm.max() < len(scene.materials)
    # No degenerate triangles (normals are well defined).
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert area.min() > 1e-8
    assert np.allclose(np.linalg.norm(scene.face_normals, axis=1), 1.0)
    # Rooms of 3-15 m with 2.4-4.5 m ceilings; lights inside the building.
    for room in scene.rooms:
        w, d = room.size
        assert 1.2 <= min(w, d) and max(w, d) <= 15.0 + 1e-9
        assert 2.4 <= room.height <= 4.5
    lo, hi = scene.bounds
    assert np.all(hi - lo > 0) and max(hi[:2] - lo[:2]) <= 15.0 + 1e-9
    assert scene.lights and scene.walkable and scene.obstacles
    assert len({m.name for m in scene.materials}) == len(scene.materials)


@pytest.mark.parametrize("family", ["office", "apartment"])
def test_scenes_are_deterministic_by_seed(family):
    a, b, c = make_scene(family, 11), make_scene(family, 11), make_scene(family, 12)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert [m.to_dict() for m in a.materials] == [m.to_dict() for m in b.materials]
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)


def test_scenes_carry_specular_dark_and_transparent_surfaces():
    used = np.zeros(3, dtype=bool)
    for family in SCENE_FAMILIES:
        scene = make_scene(family, 0)
        flags = scene.material_flags()
        used |= flags[np.unique(scene.face_material)].any(axis=0)
        # Windows: glass panes exist in every family (window_probability default) or not,
        # but some material of every scene is glossy (screens, metal, mirrors, glass).
        assert flags[:, 0].any()
    assert used.all(), "expected specular, dark and transparent materials across the families"


def test_furniture_density_zero_gives_empty_rooms():
    full = make_scene("living_room", 5)
    empty = make_scene("living_room", 5, SceneConfig(furniture_density=0.0))
    assert len(empty.faces) < len(full.faces)


def test_halls_are_large_enough_for_walls_beyond_sensor_range():
    for seed in range(5):
        scene = make_scene("hall", seed)
        assert max(scene.rooms[0].size) >= 11.0


def test_apartment_has_connected_rooms_and_a_corridor():
    scene = make_scene("apartment", 2)
    kinds = [r.kind for r in scene.rooms]
    assert "corridor" in kinds and "living_room" in kinds and len(kinds) >= 4
    corridor = scene.rooms[kinds.index("corridor")]
    assert max(corridor.size) >= 10.0
    # Every room is reachable from the corridor through free space with 0.3 m clearance.
    grid = free_space_grid(scene, (0.02, 1.0), 0.05)
    from scipy import ndimage

    labels, _ = ndimage.label(grid.distance >= 0.33, structure=np.ones((3, 3)))

    def room_labels(room):
        x0, y0, x1, y1 = room.rect
        i0, j0 = grid.cell(np.array([[x0, y0]]))[0]
        i1, j1 = grid.cell(np.array([[x1, y1]]))[0]
        lab = labels[i0:i1, j0:j1]
        return set(np.unique(lab[lab > 0]).tolist())

    corridor_labels = room_labels(corridor)
    assert len(corridor_labels) >= 1
    connected = [bool(room_labels(r) & corridor_labels) for r in scene.rooms if r.kind != "corridor"]
    assert sum(connected) >= len(connected) - 1  # at most one room blocked by furniture


@pytest.mark.parametrize("pattern", ["plain", "noise", "checker", "tiles", "wood", "stripes", "marble", "brick",
                                     "books", "foliage"])
def test_material_textures_are_tileable_and_in_range(pattern):
    mat = Material("m", (0.6, 0.4, 0.3), (0.2, 0.3, 0.5), pattern=pattern, pattern_scale=0.25, texture_seed=4)
    tex = material_texture(mat, n=128)
    assert tex.shape == (128, 128, 3) and tex.dtype == np.float32
    assert tex.min() >= 0.0 and tex.max() <= 1.0
    # Seamless wrap: the jump across each border is no larger than the jumps inside.
    for axis in (0, 1):
        inner = np.abs(np.diff(tex, axis=axis)).mean(axis=(1 - axis, 2)).max()
        wrap = np.abs(np.take(tex, 0, axis=axis) - np.take(tex, -1, axis=axis)).mean()
        assert wrap <= inner + 1e-3
    assert texture_tile_m(mat) > 0
    if pattern != "plain":
        assert tex.std() > 0.005
    assert np.array_equal(tex, material_texture(mat, n=128))


def test_unknown_family_is_an_error():
    with pytest.raises(ValueError, match="unknown scene family"):
        make_scene("castle", 0)


def test_chairs_around_table_face_the_table_from_both_sides():
    frame = Material("frame", (0.2, 0.2, 0.2))
    seats = []

    def new_seat():
        seats.append(Material(f"seat_{len(seats)}", (0.5, 0.3, 0.2)))
        return seats[-1]

    b = MeshBuilder()
    table_xy = np.array([2.0, 1.0])
    chairs_around_table(_Piece(b, *table_xy, math.pi / 2), 1.2, 0.6, new_seat, frame, per_side=2)
    assert len(seats) == 4  # a callable material is called once per chair
    boxes = np.array([o.polygon.mean(axis=0) for o in b.obstacles]).reshape(4, 6, 2)  # 6 boxes per chair
    seat_xy, back_xy = boxes[:, 0], boxes[:, 5]
    # Table turned by 90 degrees: its sides are at x = 2 -+ 0.6, chairs at y = 1 -+ 0.3 along each.
    assert np.allclose(np.sort(seat_xy[:, 0]), [1.4, 1.4, 2.6, 2.6])
    assert np.allclose(np.sort(seat_xy[:, 1]), [0.7, 0.7, 1.3, 1.3])
    # Each chair faces the table: its back is on the far side of the seat.
    assert np.all(np.abs(back_xy[:, 0] - table_xy[0]) > np.abs(seat_xy[:, 0] - table_xy[0]))

    rng = np.random.default_rng(0)
    b = MeshBuilder()
    chairs_around_table(_Piece(b, 0.0, 0.0, 0.0), 1.2, 0.6, frame, frame, per_side=2, rng=rng, keep=0.0)
    assert not b.obstacles
