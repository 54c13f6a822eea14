"""Octree storage: index (dense and hashed), node chains, pools, summaries, pruning."""

from __future__ import annotations

import numpy as np

import octree_helpers as oh
from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping import octree as ot
from pdcmap.mapping.octree import (BK_SCALE, M_HASH_LIVE, ND_BLOCK, ND_MASK, ND_MAX, ND_MIN, ND_O,
                                   ND_UNOBS, ND_W, Octree)


def test_levels_use_dense_grids_up_to_128_cubed_then_a_hash():
    t = Octree(1024)
    assert not t.hashed and t.dense.nbytes < 10_000_000  # 128^3 int32 block index + nodes
    t = Octree(2048)
    assert t.hashed
    assert t.linfo[3, 0] == -1 and t.linfo[4, 0] >= 0  # block level hashed, 16-voxel level dense
    assert t.n_nodes == 1  # the root


def test_hash_index_matches_a_dict_through_inserts_deletes_and_growth():
    t = Octree(4096)  # levels 3 and 4 hashed
    rng = np.random.default_rng(0)
    ref = {}
    for step in range(6):
        keys = {(int(lv), *map(int, rng.integers(0, 4096 >> lv, 3))) for lv in rng.integers(3, 5, 3000)}
        t.reserve(len(keys), 0)
        T = t.arrays()
        for i, key in enumerate(keys):
            oh.index_insert(T, *key, 1000 * step + i)
            ref[key] = 1000 * step + i
        doomed = list(ref)[:: 3]
        for key in doomed:
            oh.index_remove(T, *key)
            del ref[key]
        assert t.meta[M_HASH_LIVE] == len(ref)
        for key, val in list(ref.items())[:500]:
            assert oh.find_node(T, *key) == val
        for key in doomed[:200]:
            assert oh.find_node(T, *key) == -1
    assert t.hkeys.shape[0] >= 2 * len(ref)


def test_ensure_node_builds_the_chain_with_inherited_values():
    t = Octree(256)  # levels 3..8
    T = t.arrays()
    root = oh.find_node(T, 8, 0, 0, 0)
    t.nd_f[root, ND_O] = -3.0
    t.nd_u[root, ND_W] = 2
    t.reserve(16, 4)
    T = t.arrays()
    nid = oh.find_or_make_node(T, 3, 5, 17, 30)
    assert t.n_nodes == 6  # levels 7, 6, 5, 4, 3 created
    for lv in range(3, 8):
        s = lv - 3
        n = oh.find_node(T, lv, 5 >> s, 17 >> s, 30 >> s)
        assert n >= 0 and t.nd_f[n, ND_O] == -3.0 and t.nd_u[n, ND_W] == 2
        parent = oh.find_node(T, lv + 1, 5 >> (s + 1), 17 >> (s + 1), 30 >> (s + 1))
        bit = ot.child_index(5 >> s, 17 >> s, 30 >> s)
        assert t.nd_u[parent, ND_MASK] == 1 << bit
    assert oh.find_or_make_node(T, 3, 5, 17, 30) == nid  # idempotent
    bid, new = oh.find_or_make_block(T, 5, 17, 30, 1)
    assert new and t.nd_i[nid, ND_BLOCK] == bid and t.bk_i[bid, BK_SCALE] == 1
    assert (t.bk_o[bid, :64] == -3.0).all() and (t.bk_w[bid, :64] == 2).all()
    assert oh.find_or_make_block(T, 5, 17, 30, 0) == (bid, False)
    # A voxel inside the block reads the block; one elsewhere reads the finest node.
    t.bk_o[bid, 0] = 4.0
    assert oh.voxel_value(T, 40, 136, 240) == (np.float32(4.0), 2)
    assert oh.voxel_value(T, 0, 0, 0) == (np.float32(-3.0), 2)


def test_pools_reuse_released_slots():
    t = Octree(256)
    t.reserve(64, 16)
    T = t.arrays()
    bids = [oh.find_or_make_block(T, i, 0, 0, 0)[0] for i in range(8)]
    hw = int(t.meta[ot.M_BLOCKS_HW])
    for b in bids[:4]:
        oh.release_block(T, b)
    assert t.n_blocks == 4
    again = [oh.find_or_make_block(T, i, 0, 0, 0)[0] for i in range(4)]
    assert sorted(again) == sorted(bids[:4]) and int(t.meta[ot.M_BLOCKS_HW]) == hw


def test_refresh_summarises_children_and_prunes_saturated_free_space():
    t = Octree(256)
    T, stack, kids = oh.free_children(t)
    parent = oh.find_node(T, 4, 0, 0, 0)
    # One child still partly occupied: summary only, no pruning.
    t.nd_f[kids[3], ND_O] = 2.5
    oh.refresh(T, kids[3], -95.0, 20, stack)
    oh.refresh(T, parent, -95.0, 20, stack)
    assert t.nd_u[parent, ND_MASK] == 255
    assert t.nd_f[parent, ND_MAX] == 2.5 and t.nd_f[parent, ND_MIN] == -103.0
    assert t.nd_u[parent, ND_UNOBS] == 0
    # All saturated: the children go, the parent keeps the least free value.
    t.nd_f[kids[3], ND_O] = -99.0
    oh.refresh(T, kids[3], -95.0, 20, stack)
    nodes_before = t.n_nodes
    oh.refresh(T, parent, -95.0, 20, stack)
    assert t.nd_u[parent, ND_MASK] == 0 and t.n_nodes == nodes_before - 8
    assert t.nd_f[parent, ND_O] == -96.0 and t.nd_u[parent, ND_W] == 20
    assert oh.find_node(T, 3, 1, 1, 1) == -1
    assert oh.voxel_value(T, 9, 9, 9) == (np.float32(-96.0), 20)


def test_hashed_map_equals_dense_map():
    """The same frames into a 2048^3 map (hashed block index) and a 256^3 map."""
    depth = np.full((48, 64), 2.0, np.float32)
    depth[10:20, 10:30] = 1.2
    depth[30:, 40:] = 0.0
    poses = [np.eye(4), np.eye(4)]
    poses[1][:3, 3] = (0.1, -0.05, 0.2)
    small = OccupancyMap(MapConfig(voxel_size=0.05, map_size=12.8))
    big = OccupancyMap(MapConfig(voxel_size=0.05, map_size=102.4))
    assert big._tree.hashed and not small._tree.hashed
    for T in poses:
        small.integrate(depth, T, (55.0, 55.0, 31.5, 23.5))
        big.integrate(depth, T, (55.0, 55.0, 31.5, 23.5))
    o, obs, origin = small.dense_grid()
    pts = (origin + (np.argwhere(np.ones(o.shape, bool)) + 0.5) * 0.05)
    np.testing.assert_array_equal(big.observed(pts), obs.reshape(-1))
    np.testing.assert_allclose(big.log_odds(pts), o.reshape(-1), atol=1e-5)
    assert small.free_volume(0.03) > 1.0
    assert abs(big.free_volume(0.03) - small.free_volume(0.03)) < 1e-9
    assert big.n_blocks == small.n_blocks


def test_export_round_trip_is_exact():
    m = OccupancyMap(MapConfig(voxel_size=0.05, map_size=6.4))
    depth = np.full((48, 64), 2.0, np.float32)
    m.integrate(depth, np.eye(4), (55.0, 55.0, 31.5, 23.5))
    ex = m._tree.export()
    back = Octree.from_export(m.size_voxels, ex)
    ex2 = back.export()
    assert ex.keys() == ex2.keys()
    for k in ex:
        np.testing.assert_array_equal(ex[k], ex2[k])
    assert back.n_blocks == m.n_blocks and back.n_nodes == m.n_nodes
