"""Bounded free-space-only evidence (``SensorConfig.free_only_cap``): repeated free-only
overshoots stop adding up at the cap while sensor evidence does not, the cap off (or not
reached) changes nothing, the sensor overrides, the counts survive save / load."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import octree_helpers as oh
import pytest

from pdcmap.mapping import MapConfig, OccupancyMap, SensorConfig
from pdcmap.mapping.integrator import _coarsen, _refine
from pdcmap.mapping.octree import (FO_CAP_MAX, FO_CLOSED, FO_CLOSED_SAVED, ND_FO, ND_MASK, Octree, cell_count,
                                   pack_counts, set_cell_count, unpack_counts)
from pdcmap.mapping.pyramid import PARTLY_VALID, build_pyramid_packed

L_MIN = -5.015
INTR = (40.0, 40.0, 31.5, 23.5)  # 64 x 48 pixels, a wide view: large octants fit in it
H, W = 48, 64


def _map(cap: int) -> OccupancyMap:
    """5.12 m cube of 5 cm voxels, camera at the origin looking along +z."""
    return OccupancyMap(MapConfig(voxel_size=0.05, map_size=5.12, origin=(-2.56, -2.56, -0.5),
                                  sensor=replace(SensorConfig(), free_only_cap=cap)))


def _wall(z: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    depth = np.full((H, W), z, np.float32)
    return depth, np.full_like(depth, 0.02)


def _ray_points(z_values) -> np.ndarray:
    """Points on the optical axis (voxel centres off the axis' voxel faces)."""
    z = np.asarray(z_values, np.float64)
    return np.stack([np.full_like(z, 0.025), np.full_like(z, 0.025), z], axis=1)


def _grid(m: OccupancyMap) -> tuple[np.ndarray, np.ndarray]:
    o, obs, _ = m.dense_grid(m.origin, m.origin + m.config.cube_size)
    return o, obs


def test_repeated_free_only_frames_stop_at_the_cap_while_sensor_frames_add_up():
    depth, sigma = _wall(4.0)
    fo = np.ones((H, W), bool)
    capped, sensor = _map(3), _map(3)
    for _ in range(8):
        stats = capped.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
        sensor.integrate(depth, np.eye(4), INTR, sigma=sigma)
    assert stats["free_octants"] > 0  # the free space near the camera went through the bulk path
    pts = _ray_points(np.arange(0.3, 3.8, 0.05))
    np.testing.assert_allclose(capped.log_odds(pts), 3 * L_MIN, rtol=1e-5)
    np.testing.assert_allclose(sensor.log_odds(pts), 8 * L_MIN, rtol=1e-5)
    # Everywhere, not only on the axis: no cell holds more than three free-only updates.
    o, obs = _grid(capped)
    assert obs.any() and o[obs].min() >= 3 * L_MIN * (1 + 1e-5)
    counts = capped._tree.nd_u[capped._tree.live_node_ids(), ND_FO]
    assert counts.max() == 3


def test_the_cap_off_or_not_reached_changes_no_value():
    """Mixed frames (free-only and sensor pixels side by side, as at a hole's border):
    cap 0 and a cap never reached give the same values everywhere; the sensor half keeps
    adding up under a small cap while the free-only half stops."""
    rng = np.random.default_rng(5)
    fo = np.zeros((H, W), bool)
    fo[:, : W // 2] = True
    fo[10:20, 40:50] = True  # an island of completed pixels inside the measured half
    maps = {cap: _map(cap) for cap in (0, 2, FO_CAP_MAX)}
    for _ in range(5):
        depth = (4.0 + rng.normal(0, 0.01, (H, W))).astype(np.float32)
        sigma = np.full_like(depth, 0.02)
        for m in maps.values():
            m.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    o0, obs0 = _grid(maps[0])
    o_big, obs_big = _grid(maps[FO_CAP_MAX])
    np.testing.assert_array_equal(obs0, obs_big)
    np.testing.assert_array_equal(o0, o_big)
    # Under cap 2, left of the image centre (free only) stops at 2 l_min, right goes on.
    z = np.arange(0.5, 3.5, 0.1)
    left = np.stack([-0.3 * z, np.zeros_like(z) + 0.025, z], axis=1)  # u ~ 31.5 - 12 px
    right = np.stack([0.3 * z, np.zeros_like(z) + 0.025, z], axis=1)
    np.testing.assert_allclose(maps[2].log_odds(left), 2 * L_MIN, rtol=1e-5)
    np.testing.assert_allclose(maps[2].log_odds(right), 5 * L_MIN, rtol=1e-5)
    np.testing.assert_allclose(maps[0].log_odds(left), 5 * L_MIN, rtol=1e-5)


def test_sensor_pixels_alone_give_the_same_map_with_or_without_the_cap():
    rng = np.random.default_rng(1)
    a, b = _map(0), _map(4)
    for i in range(4):
        depth = (3.0 + 0.5 * np.sin(np.arange(W) / 7.0)[None, :] + rng.normal(0, 0.01, (H, W))).astype(np.float32)
        T = np.eye(4)
        T[0, 3] = 0.05 * i
        a.integrate(depth, T, INTR)
        b.integrate(depth, T, INTR)
    sa, sb = a.state_dict(), b.state_dict()
    for key in ("tree.node_f", "tree.node_i", "tree.block_o", "tree.block_w", "tree.block_f", "tree.block_i"):
        np.testing.assert_array_equal(sa[key], sb[key])


def test_a_voxel_the_sensor_sees_occupied_is_not_held_free_by_completion_evidence():
    """The completion overshoots a wall at 2 m (it says 3 m) in four views; then the
    sensor sees the wall once. With the cap the wall's voxels turn occupied and stay so
    under more overshooting views; without it the completion's evidence outweighs the
    sensor's."""
    overshoot, sigma = _wall(3.0)
    wall, wall_sigma = _wall(2.0)
    fo = np.ones((H, W), bool)
    at_wall = _ray_points([2.025])
    results = {}
    for cap in (0, 6):
        m = _map(cap)
        for _ in range(4):
            m.integrate(overshoot, np.eye(4), INTR, sigma=sigma, free_only=fo)
        assert m.log_odds(at_wall)[0] < 0  # carved free
        m.integrate(wall, np.eye(4), INTR, sigma=wall_sigma)
        results[cap] = float(m.log_odds(at_wall)[0])
        for _ in range(4):
            m.integrate(overshoot, np.eye(4), INTR, sigma=sigma, free_only=fo)
        results[(cap, "after")] = float(m.log_odds(at_wall)[0])
    assert results[0] < 0  # today: four overshoots outvote the sensor
    assert results[6] > 0 and results[(6, "after")] == results[6]


def test_save_and_load_keep_the_counts(tmp_path):
    depth, sigma = _wall(4.0)
    fo = np.ones((H, W), bool)
    fo[:, :8] = False
    kept, reloaded = _map(3), _map(3)
    for _ in range(2):
        kept.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
        reloaded.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    reloaded = OccupancyMap.load(reloaded.save(tmp_path / "m.pdcmap"))
    for _ in range(3):
        kept.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
        reloaded.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    a, b = kept.state_dict(), reloaded.state_dict()
    # Counts reached the cap in front of the wall; the wall behind sensor pixels is closed.
    # Files keep a byte per cell, closed as 255 (the format from before the counts were packed).
    assert "tree.block_c" in a and a["tree.block_c"].shape[1] == 512
    assert np.isin([3, FO_CLOSED_SAVED], a["tree.block_c"]).all() and FO_CLOSED not in a["tree.block_c"]
    for key in a:
        if key.startswith("tree."):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    np.testing.assert_allclose(reloaded.log_odds(_ray_points([1.0, 2.0])), 3 * L_MIN, rtol=1e-5)


def test_a_version_1_state_loads_with_zero_counts():
    depth, sigma = _wall(4.0)
    m = _map(0)
    m.integrate(depth, np.eye(4), INTR, sigma=sigma)
    state = m.state_dict()
    assert "tree.block_c" not in state  # the cap off: no counts saved
    state["version"] = 1
    state["tree.node_u"] = state["tree.node_u"][:, :3]  # version 1 had three columns
    old = OccupancyMap.from_state_dict(state)
    np.testing.assert_array_equal(old.log_odds(_ray_points([1.0, 3.0])), m.log_odds(_ray_points([1.0, 3.0])))
    assert old._tree.nd_u[old._tree.live_node_ids(), ND_FO].max() == 0


def test_the_cap_is_validated():
    with pytest.raises(ValueError, match="free_only_cap"):
        SensorConfig(free_only_cap=FO_CLOSED)
    with pytest.raises(ValueError, match="free_only_cap"):
        SensorConfig(free_only_cap=-1)


def test_cell_counts_are_packed_two_to_a_byte():
    rng = np.random.default_rng(7)
    cells = rng.integers(0, 16, (3, 512)).astype(np.uint8)
    packed = pack_counts(cells)
    assert packed.shape == (3, 256)
    np.testing.assert_array_equal(unpack_counts(packed), cells)
    assert all(cell_count(packed, 1, c) == cells[1, c] for c in range(512))
    set_cell_count(packed, 1, 201, 15)  # the high half of byte 100: its pair, cell 200, stays
    set_cell_count(packed, 1, 40, 0)
    cells[1, 201], cells[1, 40] = 15, 0
    np.testing.assert_array_equal(unpack_counts(packed), cells)


def test_a_map_file_with_counts_out_of_range_is_refused():
    depth, sigma = _wall(4.0)
    m = _map(3)
    m.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=np.ones((H, W), bool))
    state = m.state_dict()
    state["tree.block_c"] = state["tree.block_c"].copy()
    state["tree.block_c"][0, 0] = 20
    with pytest.raises(ValueError, match="free-only counts"):
        OccupancyMap.from_state_dict(state)


def test_the_pyramid_flags_footprints_with_free_only_and_sensor_pixels():
    depth = np.full((8, 8), 2.0, np.float32)
    depth[0, 0] = 0.0
    inv3 = np.full((8, 8), 1.0 / 0.06, np.float32)
    inv3[:, :4] *= -1  # left half free space only
    pyr = build_pyramid_packed(np.stack([depth, inv3], axis=-1))
    lv1 = pyr.level(1)
    np.testing.assert_array_equal(lv1["has_free_only"], np.repeat([[True, True, False, False]], 4, axis=0))
    np.testing.assert_array_equal(lv1["has_sensor"], ~lv1["has_free_only"])
    top = pyr.level(pyr.n_levels - 1)
    assert top["has_free_only"][0, 0] and top["has_sensor"][0, 0] and top["status"][0, 0] == PARTLY_VALID


def test_coarsening_keeps_the_largest_count_and_refining_copies_it():
    rng = np.random.default_rng(4)
    o = rng.uniform(-10, 0, (1, 512)).astype(np.float32)
    w = np.ones((1, 512), np.uint8)
    cells = rng.integers(0, 16, (1, 512)).astype(np.uint8)
    c = pack_counts(cells)
    expected = cells[0].reshape(4, 2, 4, 2, 4, 2).max(axis=(1, 3, 5)).ravel()
    _coarsen(o, w, c, 0, 0, True)
    np.testing.assert_array_equal(unpack_counts(c)[0, :64], expected)
    _refine(o, w, c, 0, 1, True)
    np.testing.assert_array_equal(unpack_counts(c)[0].reshape(8, 8, 8), np.repeat(np.repeat(np.repeat(
        expected.reshape(4, 4, 4), 2, axis=0), 2, axis=1), 2, axis=2))


def test_pruning_keeps_the_largest_count_and_new_nodes_and_blocks_inherit_it():
    t = Octree(256, free_only_cap=10)
    T, stack, kids = oh.free_children(t, counts=range(8))  # own-region counts 0..7
    bid, _ = oh.find_or_make_block(T, 1, 1, 0, 0)  # kid 6's block inherits its value and count 6
    assert (unpack_counts(t.bk_c[bid:bid + 1]) == 6).all() and t.bk_o[bid, 0] == np.float32(-102.0)
    set_cell_count(t.bk_c, bid, 100, 9)
    oh.refresh(T, kids[6], -95.0, 20, stack)
    parent = oh.find_node(T, 4, 0, 0, 0)
    oh.refresh(T, parent, -95.0, 20, stack)
    assert t.nd_u[parent, ND_MASK] == 0  # pruned
    assert t.nd_u[parent, ND_FO] == 9  # the largest count below it
    child = oh.find_or_make_node(T, 3, 1, 0, 1)  # created again: inherits the parent's count
    assert t.nd_u[child, ND_FO] == 9


def _prunable_at_the_bound(m: OccupancyMap, cap: int) -> int:
    """Live blocks fully observed, every cell at the cap and max o <= cap x l_min."""
    from pdcmap.mapping.octree import BK_MAX, BK_NODE, BK_SCALE, BK_UNOBS, M_BLOCKS_HW

    t = m._tree
    n = 0
    for b in np.flatnonzero(t.bk_i[: int(t.meta[M_BLOCKS_HW]), BK_NODE] >= 0):
        cells = (8 >> t.bk_i[b, BK_SCALE]) ** 3
        n += bool(t.bk_f[b, BK_MAX] <= 0.999 * cap * L_MIN and t.bk_i[b, BK_UNOBS] == 0
                  and unpack_counts(t.bk_c[b:b + 1])[0, :cells].min() >= cap)
    return n


def test_blocks_saturated_at_the_bound_are_pruned_without_changing_a_value():
    """Free space carved by the completion alone stops at cap x l_min, far from the
    sensor's saturation (-95): its blocks are pruned once every cell is at the cap, the
    values stay those of a map that keeps them, later completion views change nothing,
    and sensor views still add up there."""
    depth, sigma = _wall(4.0)
    fo = np.ones((H, W), bool)
    capped, kept = _map(3), _map(FO_CAP_MAX)  # never reached, nothing pruned at the bound
    for _ in range(2):
        capped.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    before = capped.n_blocks
    capped.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    for _ in range(3):
        kept.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    assert capped.n_blocks < before < kept.n_blocks + 1
    assert _prunable_at_the_bound(capped, 3) == 0
    o_capped, obs_capped = _grid(capped)
    o_kept, obs_kept = _grid(kept)
    np.testing.assert_array_equal(obs_capped, obs_kept)
    np.testing.assert_array_equal(o_capped, o_kept)
    pruned_blocks = capped.n_blocks
    for _ in range(3):
        capped.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    assert capped.n_blocks == pruned_blocks
    np.testing.assert_array_equal(_grid(capped)[0], o_capped)
    pts = _ray_points(np.arange(0.3, 3.8, 0.05))
    np.testing.assert_allclose(capped.log_odds(pts), 3 * L_MIN, rtol=1e-5)
    capped.integrate(depth, np.eye(4), INTR, sigma=sigma)  # the sensor sees the wall
    assert (capped.log_odds(pts) < 3 * L_MIN * (1 + 1e-3)).all()


def _axis_segments(n: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """n copies of the optical axis' segment from 0.3 m to 0.8 m (the near range)."""
    return np.repeat(_ray_points([0.3]), n, axis=0), np.repeat(_ray_points([0.8]), n, axis=0)


def test_the_sensor_free_query_tells_sensor_evidence_from_free_only_evidence():
    """However many free-only views carve a voxel, it does not read as seen free by the
    sensor; one sensor view does, also below the cap, where the completion's share (c
    updates, c < K) is known from the count, not only the bound K x l_min."""
    depth, sigma = _wall(4.0)
    fo = np.ones((H, W), bool)
    a, b = _axis_segments()
    m = _map(6)
    assert not m.segments_sensor_free(a, b)[0]  # unobserved
    for _ in range(10):
        m.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    assert m.log_odds(_ray_points([0.5]))[0] < 0 and not m.segments_sensor_free(a, b)[0]
    m = _map(6)
    for _ in range(2):
        m.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    m.integrate(depth, np.eye(4), INTR, sigma=sigma)
    o = m.log_odds(_ray_points(np.arange(0.3, 0.8, 0.05)))
    np.testing.assert_allclose(o, 3 * L_MIN, rtol=1e-5)  # above K x l_min: the bound alone says nothing
    assert m.segments_sensor_free(a, b)[0]
    # A segment leaving the observed space fails.
    assert not m.segments_sensor_free(_ray_points([0.3]), _ray_points([4.5]))[0]
    with pytest.raises(ValueError, match="free_only_cap 0"):
        _map(0).segments_sensor_free(a, b)
    with pytest.raises(ValueError, match="margin"):
        m.segments_sensor_free(a, b, margin=0.0)
    with pytest.raises(ValueError, match="shapes"):
        m.segments_sensor_free(a, np.zeros((2, 3)))


def test_a_block_at_the_bound_is_kept_where_pruning_would_erase_sensor_evidence():
    """The completion carves the near range to the bound (every cell at the cap), then a
    frame measures a patch of it: the patch's cells now hold sensor evidence and their
    blocks' other cells do not. Pruning such a block to its maximum would forget what the
    sensor saw; it is kept, while the blocks the patch does not reach are pruned."""
    depth, sigma = _wall(4.0)
    fo = np.ones((H, W), bool)
    m = _map(3)
    for _ in range(3):
        m.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    pruned = m.n_blocks
    patch = fo.copy()
    patch[20:28, 28:36] = False  # 8 x 8 sensor pixels around the optical axis
    m.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=patch)
    a, b = _axis_segments()
    assert m.segments_sensor_free(a, b)[0]
    off_patch = np.array([[0.6, 0.4, 0.3]]), np.array([[1.6, 1.1, 0.8]])  # rays through free-only pixels
    assert not m.segments_sensor_free(*off_patch)[0]
    assert pruned < m.n_blocks < _blocks_of_a_map_that_keeps_them(depth, sigma, fo)
    for _ in range(2):  # more of the same: the evidence stays
        m.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=patch)
    assert m.segments_sensor_free(a, b)[0] and not m.segments_sensor_free(*off_patch)[0]


def _blocks_of_a_map_that_keeps_them(depth, sigma, fo) -> int:
    kept = _map(FO_CAP_MAX)  # never reached: nothing is pruned at the bound
    for _ in range(3):
        kept.integrate(depth, np.eye(4), INTR, sigma=sigma, free_only=fo)
    return kept.n_blocks
