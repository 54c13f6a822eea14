"""Queries against brute force on the map's own dense grid; leaves; state round trip."""

from __future__ import annotations

import numpy as np
import pytest
from mapscene import sequence

from pdcmap.mapping import MapConfig, OccupancyMap

VOXEL = 0.04


@pytest.fixture(scope="module")
def room_map():
    scene, intr, frames = sequence(8, width=160, height=120, holes=False)
    m = OccupancyMap(MapConfig(voxel_size=VOXEL, map_size=10.24, origin=(-5.12, -5.12, -4.0)))
    for depth, T in frames:
        m.integrate(depth, T, intr)
    o, obs, origin = m.dense_grid()
    return m, o, obs, origin, (scene, intr, frames)


def _grid_value(o, obs, origin, pts):
    idx = np.floor((pts - origin) / VOXEL).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < o.shape), axis=1)
    val = np.zeros(len(pts), np.float32)
    seen = np.zeros(len(pts), bool)
    i = idx[inside]
    val[inside] = o[i[:, 0], i[:, 1], i[:, 2]]
    seen[inside] = obs[i[:, 0], i[:, 1], i[:, 2]]
    return val, seen


def test_point_queries_match_the_dense_grid(room_map):
    m, o, obs, origin, _ = room_map
    rng = np.random.default_rng(0)
    lo, hi = m.observed_bounds()
    pts = rng.uniform(lo - 0.3, hi + 0.3, (20000, 3))
    val, seen = _grid_value(o, obs, origin, pts)
    np.testing.assert_array_equal(m.observed(pts), seen)
    np.testing.assert_array_equal(m.log_odds(pts), val)
    cls = m.classify(pts, free_threshold_log_odds=-3.0)
    np.testing.assert_array_equal(cls == 1, seen & (val < -3.0))
    np.testing.assert_array_equal(cls == 2, seen & (val > 0))
    assert (cls == 1).sum() > 1000 and (cls == 2).sum() > 100
    # Outside the cube and NaN: unobserved.
    far = np.array([[100.0, 0, 0], [np.nan, 0, 0]])
    assert not m.observed(far).any() and (m.log_odds(far) == 0).all()


def test_volumes_and_leaves_are_consistent(room_map):
    m, o, obs, origin, _ = room_map
    v = VOXEL ** 3
    for p in (0.0004, 0.03, 0.5):
        thr = np.log(p / (1 - p))
        assert np.isclose(m.free_volume(p), (obs & (o < thr)).sum() * v, rtol=1e-9)
    assert np.isclose(m.occupied_volume(), (obs & (o > 0)).sum() * v, rtol=1e-9)
    leaves = m.leaves()
    assert leaves.observed.all()
    size = leaves.size
    assert ((size & (size - 1)) == 0).all() and (leaves.coords % size[:, None] == 0).all()
    assert size.max() >= 8  # free space integrated in bulk exists
    # The leaves tile the observed voxels exactly once.
    count = np.zeros(o.shape, np.int32)
    start = np.round((origin - m.origin) / VOXEL).astype(np.int64)
    rel = leaves.coords - start
    ones = rel[size == 1]
    np.add.at(count, (ones[:, 0], ones[:, 1], ones[:, 2]), 1)
    for (x, y, z), s in zip(rel[size > 1], size[size > 1]):
        count[max(x, 0):x + s, max(y, 0):y + s, max(z, 0):z + s] += 1
    np.testing.assert_array_equal(count, obs.astype(np.int32))
    assert np.isclose(leaves.volume_m3.sum(), obs.sum() * v)
    free = leaves.log_odds < np.log(0.03 / 0.97)
    assert np.isclose(leaves.volume_m3[free].sum(), m.free_volume(0.03))
    np.testing.assert_allclose(leaves.centres_m[:3], m.origin + (leaves.coords[:3] + size[:3, None] / 2) * VOXEL)
    # All stored cells, unobserved included, cover at least the observed ones.
    every = m.leaves(observed_only=False)
    assert len(every) > len(leaves) and (~every.observed).any()
    # A box restricts the leaves to those touching it.
    a = start + np.array(o.shape) // 2
    part = m.leaves(lo=m.origin + (a + 0.5) * VOXEL, hi=m.origin + (a + 9.5) * VOXEL)
    assert 0 < len(part) < len(leaves)
    ends = part.coords + part.size[:, None]
    assert ((ends > a) & (part.coords < a + 10)).all()


def test_max_log_odds_in_box_matches_brute_force(room_map):
    m, o, obs, origin, _ = room_map
    rng = np.random.default_rng(1)
    oo = np.where(obs, o, 0.0)
    n_neg = 0
    for _ in range(60):
        a = rng.integers(0, np.array(o.shape) - 2)
        b = a + rng.integers(1, 40, 3)
        b = np.minimum(b, o.shape)
        lo = origin + a * VOXEL + 0.25 * VOXEL
        hi = origin + b * VOXEL - 0.25 * VOXEL
        got = m.max_log_odds_in_box(lo, hi)
        want = oo[a[0]:b[0], a[1]:b[1], a[2]:b[2]].max()
        assert np.isclose(got, want, atol=1e-6), (a, b, got, want)
        n_neg += got < 0
    assert n_neg > 0
    # Boxes reaching outside the map count the outside as unknown.
    assert m.max_log_odds_in_box(m.origin - 1.0, m.origin + 0.1) == 0.0
    with pytest.raises(ValueError):
        m.max_log_odds_in_box([0, 0, 1], [0, 0, 0])


def test_segment_queries_agree_with_fine_sampling(room_map):
    m, o, obs, origin, _ = room_map
    rng = np.random.default_rng(2)
    lo, hi = m.observed_bounds()
    a = rng.uniform(lo, hi, (300, 3))
    b = a + rng.normal(0, 0.5, (300, 3))
    got = m.segments_free(a, b, threshold=-1.0)
    assert got.sum() > 10 and (~got).sum() > 10
    t = np.linspace(0, 1, 2000)
    agree = 0
    for i in range(len(a)):
        pts = a[i] + t[:, None] * (b[i] - a[i])
        val, seen = _grid_value(o, obs, origin, pts)
        sampled = bool((seen & (val < -1.0)).all())
        if got[i]:
            assert sampled  # the voxel walk is never less strict than sampling
        agree += got[i] == sampled
    assert agree >= 0.97 * len(a)
    assert m.is_segment_free(a[np.argmax(got)], b[np.argmax(got)], -1.0)
    assert not m.is_segment_free(m.origin - 1.0, m.origin + 1.0)


def test_dense_grid_box_and_default(room_map):
    m, o, obs, origin, _ = room_map
    lo, hi = m.observed_bounds()
    np.testing.assert_allclose(origin, lo)
    assert o.shape == tuple(np.round((hi - lo) / VOXEL).astype(int))
    sub_o, sub_obs, sub_origin = m.dense_grid(lo + 0.5, lo + 1.0)
    i0 = np.round((sub_origin - origin) / VOXEL).astype(int)
    sx, sy, sz = sub_o.shape
    np.testing.assert_array_equal(sub_o, o[i0[0]:i0[0] + sx, i0[1]:i0[1] + sy, i0[2]:i0[2] + sz])
    np.testing.assert_array_equal(sub_obs, obs[i0[0]:i0[0] + sx, i0[1]:i0[1] + sy, i0[2]:i0[2] + sz])


def test_empty_map_queries():
    m = OccupancyMap(MapConfig(voxel_size=0.1, map_size=3.2))
    o, obs, origin = m.dense_grid()
    assert o.shape == (0, 0, 0) and m.observed_bounds() is None
    assert m.free_volume(0.5) == 0.0 and m.occupied_volume() == 0.0
    assert len(m.leaves()) == 0 and len(m.leaves(observed_only=False)) == 1
    assert m.max_log_odds_in_box([0, 0, 0], [0.5, 0.5, 0.5]) == 0.0
    assert not m.is_segment_free([0, 0, 0], [0.5, 0, 0])
    np.testing.assert_array_equal(m.classify(np.zeros((3, 3))), 0)


def test_state_dict_round_trip_is_exact_and_complete(room_map, tmp_path):
    m, o, obs, origin, (scene, intr, frames) = room_map
    state = m.state_dict()
    back = OccupancyMap.from_state_dict(state)
    state2 = back.state_dict()
    assert state.keys() == state2.keys()
    for k, v in state.items():
        if isinstance(v, np.ndarray):
            assert v.dtype == state2[k].dtype
            np.testing.assert_array_equal(v, state2[k])
        else:
            assert v == state2[k]
    assert back.config == m.config and back.frames_integrated == m.frames_integrated
    o2, obs2, origin2 = back.dense_grid()
    np.testing.assert_array_equal(o2, o)
    np.testing.assert_array_equal(obs2, obs)
    # Both maps go on identically: the state holds everything integration needs.
    copy = OccupancyMap.from_state_dict(state)
    for depth, T in frames[:2]:
        copy.integrate(depth, T, intr)
        back.integrate(depth, T, intr)
    s1, s2 = copy.state_dict(), back.state_dict()
    for k in s1:
        if isinstance(s1[k], np.ndarray):
            np.testing.assert_array_equal(s1[k], s2[k])
    # Through the file format.
    path = m.save(tmp_path / "room.pdcmap")
    loaded = OccupancyMap.load(path)
    np.testing.assert_array_equal(loaded.dense_grid()[0], o)


def test_from_state_dict_rejects_foreign_states(room_map):
    m = room_map[0]
    state = m.state_dict()
    with pytest.raises(ValueError, match="format"):
        OccupancyMap.from_state_dict({**state, "format": "other"})
    with pytest.raises(ValueError, match="version"):
        OccupancyMap.from_state_dict({**state, "version": 99})
    with pytest.raises(ValueError, match="size"):
        OccupancyMap.from_state_dict({**state, "size_voxels": 8})
    bad = dict(state)
    bad["tree.node_i"] = bad["tree.node_i"].copy()
    bad["tree.node_i"][:, 0] = 99
    with pytest.raises(ValueError):
        OccupancyMap.from_state_dict(bad)


def test_merged_leaves_describe_the_same_field(room_map):
    m, o, obs, origin, _ = room_map
    start = np.round((origin - m.origin) / VOXEL).astype(np.int64)
    grids = []
    for merge in (False, True):
        leaves = m.leaves(merge=merge)
        grid = np.full(o.shape, np.nan, np.float32)
        rel, one = leaves.coords - start, leaves.size == 1
        grid[rel[one, 0], rel[one, 1], rel[one, 2]] = leaves.log_odds[one]
        for (x, y, z), s, v in zip(rel[~one], leaves.size[~one], leaves.log_odds[~one]):
            grid[max(x, 0):x + s, max(y, 0):y + s, max(z, 0):z + s] = v
        grids.append((len(leaves), grid))
    (n_plain, g_plain), (n_merged, g_merged) = grids
    np.testing.assert_array_equal(g_plain, g_merged)
    np.testing.assert_array_equal(np.isfinite(g_merged), obs)
    assert n_merged < n_plain


def test_first_occupied_depth_finds_a_mapped_wall():
    from pdcmap.mapping.config import interiornet

    intr = (40.0, 40.0, 15.5, 11.5)  # 32 x 24 image
    m = OccupancyMap(MapConfig(voxel_size=0.05, map_size=6.4, origin=(-3.2, -3.2, -1.0),
                               sensor=interiornet()))
    everywhere = np.ones((24, 32), bool)
    far = np.full((24, 32), 5.0)
    assert np.isinf(m.first_occupied_depth(np.eye(4), intr, everywhere, far)).all()  # empty map
    wall = np.full((24, 32), 2.0, np.float32)
    for _ in range(3):
        m.integrate(wall, np.eye(4), intr)
    z = m.first_occupied_depth(np.eye(4), intr, everywhere, far)
    assert np.isfinite(z).mean() > 0.95
    assert np.nanmax(np.abs(z[np.isfinite(z)] - 2.0)) <= 0.1  # within two voxels of the wall
    # Rays that end before the wall, and pixels outside the mask, find nothing.
    assert np.isinf(m.first_occupied_depth(np.eye(4), intr, everywhere, np.full((24, 32), 1.7))).all()
    mask = np.zeros((24, 32), bool)
    mask[5, 7] = True
    z = m.first_occupied_depth(np.eye(4), intr, mask, far)
    assert np.isfinite(z[5, 7]) and np.isinf(z[~mask]).all()
    # The same wall seen from a camera 1 m further back (pose translated along -z).
    T = np.eye(4)
    T[2, 3] = -1.0
    z = m.first_occupied_depth(T, intr, everywhere, far)
    assert abs(np.nanmedian(z[np.isfinite(z)]) - 3.0) <= 0.1
    with pytest.raises(ValueError):
        m.first_occupied_depth(np.eye(4), intr, everywhere, far[:3])


def test_first_occupied_depth_equals_a_voxel_by_voxel_march(room_map):
    """The marcher skips index lookups inside regions read from one place; its answers
    are those of looking every sample up, exactly."""
    m, o, obs, origin, (scene, intr, frames) = room_map
    h, w = 12, 16
    small = (intr[0] / 10, intr[1] / 10, intr[2] / 10, intr[3] / 10)
    rng = np.random.default_rng(0)
    fx, fy, cx, cy = small
    for k, threshold in ((3, -1.0), (6, 0.0), (1, 4.0), (5, -6.0)):
        T = frames[k][1]
        z_max = rng.uniform(0.5, 6.0, (h, w))
        got = m.first_occupied_depth(T, small, np.ones((h, w), bool), z_max, threshold=threshold)
        R, c = T[:3, :3], T[:3, 3]
        expected = np.full((h, w), np.inf)
        for v in range(h):
            for u in range(w):
                d = R @ np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
                step = VOXEL / np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
                zs, z = [], m.config.near_plane
                while z <= z_max[v, u]:
                    zs.append(z)
                    z += step
                zs = np.array(zs)
                pts = c[None, :] + zs[:, None] * d[None, :]
                hit = (m.weights(pts) > 0) & (m.log_odds(pts) > threshold)
                if hit.any():
                    expected[v, u] = zs[np.argmax(hit)]
        assert np.isfinite(expected).sum() > 20 and np.isinf(expected).sum() > 5, threshold
        np.testing.assert_array_equal(got, expected.astype(np.float32))
