"""Integration semantics: hand-checked wall, reference agreement with sigma and free-only
inputs, block scales with hysteresis, pruning, bounded memory, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mapscene import dropout_mask, sequence

from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping.octree import BK_MAX, BK_SCALE, BK_UNOBS, BK_X, BK_Y, BK_Z
from pdcmap.mapping.reference import DenseReferenceMap

L_MAX = 5.015


def _pose(cam_z: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = cam_z
    return T


class Intr:
    """Intrinsics given as an object with attributes (as pdcmap.data.Intrinsics is)."""

    def __init__(self, fx, fy, cx, cy):
        self.fx, self.fy, self.cx, self.cy = fx, fy, cx, cy


def test_wall_values_by_hand():
    """Camera at the origin looking along +z at a wall 2 m away, sigma 0.02 m everywhere.

    f = 550 px keeps every block at scale 0 (thresholds from 8.25 m of depth at 1 cm).
    """
    cfg = MapConfig(voxel_size=0.01, map_size=5.12, origin=(-2.56, -2.56, -0.5))
    m = OccupancyMap(cfg)
    depth = np.full((48, 64), 2.0, np.float32)
    sigma = np.full_like(depth, 0.02)  # 3 sigma = 0.06; tau(2 m) = 0.06, tau / 2 = 0.03
    stats = m.integrate(depth, np.eye(4), Intr(550.0, 550.0, 31.5, 23.5), sigma=sigma)
    assert stats["valid_pixels"] == depth.size
    x = y = 0.005  # the voxel column next to the optical axis
    zs = np.array([1.005, 1.935, 1.945, 1.995, 2.005, 2.025, 2.055, 2.065, 2.2])
    pts = np.stack([np.full_like(zs, x), np.full_like(zs, y), zs], axis=1)
    d = (zs - 2.0) * np.sqrt(x * x + y * y + zs * zs) / zs
    expected = np.clip(L_MAX * np.minimum(d, 0.03) / 0.06, -L_MAX, L_MAX)
    expected[zs >= 2.065] = 0.0  # d >= tau: no update
    np.testing.assert_allclose(m.log_odds(pts), expected, rtol=1e-5, atol=1e-6)
    assert math.isclose(expected[0], -L_MAX) and math.isclose(expected[6], L_MAX * 0.5)
    np.testing.assert_array_equal(m.observed(pts), zs < 2.06)
    # Outside the frustum, behind the camera and before the near plane: unobserved.
    assert not m.observed(np.array([[0.2, 0.0, 1.0], [0.0, 0.0, -0.3], [0.0, 0.0, 0.055]])).any()
    assert (m._tree.bk_i[m._tree.live_block_ids(), BK_SCALE] == 0).all()
    # Same frame 24 more times: w caps at 20, L stays l, so o = 20 l.
    for _ in range(24):
        m.integrate(depth, np.eye(4), (550.0, 550.0, 31.5, 23.5), sigma=sigma)
    np.testing.assert_allclose(m.log_odds(pts[1:7]), 20 * expected[1:7], rtol=1e-5)
    np.testing.assert_array_equal(m.weights(pts[1:7]), 20)


def test_free_only_pixels_never_add_occupied_evidence():
    cfg = MapConfig(voxel_size=0.02, map_size=5.12, origin=(-2.56, -2.56, -0.5), max_scale=0)
    m = OccupancyMap(cfg)
    depth = np.full((48, 64), 2.0, np.float32)
    free = np.zeros(depth.shape, bool)
    free[:, :32] = True  # left half (x < 0) free space only
    m.integrate(depth, np.eye(4), (55.0, 55.0, 31.5, 23.5), free_only=free)
    zs = np.array([1.0, 1.99, 2.01, 2.03])
    left = m.log_odds(np.stack([np.full(4, -0.3), np.zeros(4), zs], axis=1))
    right = m.log_odds(np.stack([np.full(4, 0.3), np.zeros(4), zs], axis=1))
    assert (left[:2] < 0).all() and (left[2:] == 0).all()
    assert (right[:2] < 0).all() and (right[2:] > 0).all()
    assert not m.observed(np.array([[-0.3, 0.0, 2.01]]))[0]


def _compare_with_reference(level: int, n_frames: int = 6):
    scene, intr, frames = sequence(n_frames, width=160, height=120)
    cfg = MapConfig(voxel_size=0.04, map_size=10.24, origin=(-5.12, -5.12, -4.0),
                    free_space_integration_level=level)
    lo = np.floor((np.array(scene.room_lo) - 0.2 - cfg.origin_m) / 0.04).astype(np.int64)
    hi = np.ceil((np.array(scene.room_hi) + 0.2 - cfg.origin_m) / 0.04).astype(np.int64)
    ref = DenseReferenceMap(cfg, lo, hi)
    m = OccupancyMap(cfg)
    rng = np.random.default_rng(7)
    for i, (depth, T) in enumerate(frames):
        # Network-like sigma (sometimes large), and a free-only region.
        sigma = (0.01 + 0.05 * rng.random(depth.shape) ** 4).astype(np.float32)
        free_only = dropout_mask(*depth.shape, 100 + i)
        depth = depth.copy()
        depth[dropout_mask(*depth.shape, 200 + i)] = np.nan
        ref.integrate(depth, T, intr, sigma=sigma, free_only=free_only)
        m.integrate(depth, T, intr, sigma=sigma, free_only=free_only)
    o, obs, origin = m.dense_grid(ref.origin_m + 0.02, ref.origin_m + (np.array(ref.L.shape) - 0.5) * 0.04)
    assert o.shape == ref.L.shape
    return m, ref, o, obs


def test_sigma_and_free_only_match_the_reference_voxel_for_voxel():
    """Finest free-space integration is exact: the same values voxel for voxel."""
    m, ref, o, obs = _compare_with_reference(0)
    assert ref.observed.sum() > 50_000
    mismatch = obs != ref.observed
    assert mismatch.mean() < 1e-5
    both = obs & ref.observed
    err = np.abs(o[both] - ref.o[both])
    assert np.quantile(err, 0.9999) < 1e-3
    assert (o[both] > 0).sum() > 1000  # the comparison covers surfaces too


def test_coarse_free_space_stays_close_to_the_reference():
    """Coarse free-space integration groups voxels in front of partly valid pixels."""
    m, ref, o, obs = _compare_with_reference(1)
    assert (obs != ref.observed).mean() < 0.005
    for p in (0.0004, 0.03):
        thr = np.log(p / (1 - p))
        a, b = obs & (o < thr), ref.observed & (ref.o < thr)
        assert abs(int(a.sum()) - int(b.sum())) <= 0.01 * b.sum()
        assert (a & b).sum() / (a | b).sum() > 0.97
    occ_map, occ_ref = (obs & (o > 0)).sum(), (ref.observed & (ref.o > 0)).sum()
    assert abs(int(occ_map) - int(occ_ref)) <= 0.005 * occ_ref


def test_block_scale_follows_depth_with_hysteresis_and_single_steps():
    """f = 20 px at 5 cm voxels: scale thresholds at 1.5, 3 and 6 m of depth."""
    cfg = MapConfig(voxel_size=0.05, map_size=12.8)  # origin -6.4: a block spans z 2.8-3.2
    m = OccupancyMap(cfg)
    intr = (20.0, 20.0, 31.5, 23.5)
    wall_z = 3.0

    def frame(block_depth):
        cam_z = wall_z - block_depth
        m.integrate(np.full((48, 64), block_depth, np.float32), _pose(cam_z), intr)
        t = m._tree
        ids = t.live_block_ids()
        bi = t.bk_i[ids]
        # The block on the optical axis holding the wall: x, y in [-0.4, 0), z in [2.8, 3.2).
        sel = (bi[:, BK_X] == 15) & (bi[:, BK_Y] == 15) & (bi[:, BK_Z] == 23)
        assert sel.sum() == 1
        return int(bi[sel, BK_SCALE][0])

    assert frame(1.0) == 0   # new block: scale from depth directly
    assert frame(1.7) == 0   # past 1.5 m but within the 0.25 m hysteresis
    assert frame(1.8) == 1
    assert frame(1.4) == 1   # below 1.5 m, within hysteresis
    assert frame(1.2) == 0
    assert [frame(7.0) for _ in range(4)] == [1, 2, 3, 3]  # one step per frame
    assert [frame(1.0) for _ in range(4)] == [2, 1, 0, 0]
    # The wall survived the round trip through coarse scales.
    assert m.classify(np.array([[-0.2, -0.2, 3.01]]))[0] == 2


def test_new_blocks_start_at_their_scale_and_max_scale_caps():
    intr = (20.0, 20.0, 31.5, 23.5)
    for max_scale, want in ((3, 2), (1, 1), (0, 0)):
        m = OccupancyMap(MapConfig(voxel_size=0.05, map_size=12.8, max_scale=max_scale))
        m.integrate(np.full((48, 64), 4.0, np.float32), np.eye(4), intr)
        t = m._tree
        ids = t.live_block_ids()
        bi = t.bk_i[ids]
        near_wall = bi[:, BK_Z] == int((4.0 + 6.4) / 0.4)
        assert near_wall.sum() > 10
        assert (bi[near_wall, BK_SCALE] == want).all()


def test_saturated_free_space_is_pruned_and_memory_stays_bounded():
    cfg = MapConfig(voxel_size=0.02, map_size=5.12, origin=(-2.56, -2.56, -0.5),
                    free_space_integration_level=0, max_scale=0)
    m = OccupancyMap(cfg)
    depth = np.full((48, 64), 2.0, np.float32)
    intr = (55.0, 55.0, 31.5, 23.5)
    m.integrate(depth, np.eye(4), intr)
    blocks_1 = m.n_blocks
    free_pt = np.array([[0.0, 0.0, 1.0]])
    for _ in range(24):
        m.integrate(depth, np.eye(4), intr)
    assert m.n_blocks < 0.75 * blocks_1  # free blocks saturated and were pruned
    t = m._tree
    ids = t.live_block_ids()
    fully_observed = t.bk_i[ids, BK_UNOBS] == 0
    assert not (fully_observed & (t.bk_f[ids, BK_MAX] <= cfg.saturated_free_log_odds)).any()
    assert m.log_odds(free_pt)[0] <= cfg.saturated_free_log_odds
    assert m.classify(np.array([[0.0, 0.0, 2.005]]))[0] == 2
    counts = (m.n_blocks, m.n_nodes)
    for _ in range(20):
        m.integrate(depth, np.eye(4), intr)
    assert (m.n_blocks, m.n_nodes) == counts


def test_coarse_and_fine_free_space_agree_on_a_wall():
    depth = np.full((48, 64), 3.0, np.float32)
    maps = []
    for level in (0, 1, 2):
        m = OccupancyMap(MapConfig(voxel_size=0.02, map_size=10.24, free_space_integration_level=level))
        for _ in range(3):
            stats = m.integrate(depth, np.eye(4), (55.0, 55.0, 31.5, 23.5))
        maps.append((m, stats))
    (m0, s0), (m1, s1), (m2, s2) = maps
    assert s0["free_octants"] == 0 and s1["free_octants"] > 0 and s2["free_octants"] > 0
    assert s1["voxel_blocks"] < s0["voxel_blocks"]
    assert m1.n_blocks < m0.n_blocks
    for p in (0.0004, 0.03):
        assert math.isclose(m0.free_volume(p), m1.free_volume(p), rel_tol=1e-9)
        assert math.isclose(m0.free_volume(p), m2.free_volume(p), rel_tol=1e-9)
    assert math.isclose(m0.occupied_volume(), m1.occupied_volume(), rel_tol=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    ({"depth": np.zeros((4,), np.float32)}, "2-D"),
    ({"depth": np.full((4, 4), -1.0, np.float32)}, "negative"),
    ({"depth": np.zeros((4, 4), np.int32)}, "floating"),
    ({"sigma": np.ones((3, 4), np.float32)}, "sigma"),
    ({"free_only": np.ones((4, 5), bool)}, "free_only"),
    ({"T_WC": np.eye(3)}, "4x4"),
    ({"T_WC": np.diag([2.0, 1, 1, 1])}, "orthonormal"),
    ({"T_WC": np.full((4, 4), np.nan)}, "finite"),
    ({"intrinsics": (1.0, 2.0)}, "intrinsics"),
    ({"intrinsics": (0.0, 1.0, 1.0, 1.0)}, "intrinsics"),
])
def test_bad_input_is_rejected_clearly(kwargs, match):
    m = OccupancyMap(MapConfig(voxel_size=0.1, map_size=3.2))
    args = {"depth": np.ones((4, 4), np.float32), "T_WC": np.eye(4), "intrinsics": (2.0, 2.0, 1.5, 1.5)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        m.integrate(**args)
    assert m.n_blocks == 0 and m.frames_integrated == 0


def test_depth_outside_near_far_is_invalid():
    cfg = MapConfig(voxel_size=0.05, map_size=6.4, near_plane=0.5, far_plane=2.5)
    m = OccupancyMap(cfg)
    depth = np.full((48, 64), 3.0, np.float32)
    depth[:, :10] = 0.3
    stats = m.integrate(depth, np.eye(4), (55.0, 55.0, 31.5, 23.5))
    assert stats["valid_pixels"] == 0 and m.n_blocks == 0


def test_integration_is_deterministic():
    """Parallel kernels write disjoint blocks: two runs give identical states."""
    scene, intr, frames = sequence(4, width=160, height=120)
    states = []
    for _ in range(2):
        m = OccupancyMap(MapConfig(voxel_size=0.04, map_size=10.24, origin=(-5.12, -5.12, -4.0)))
        for depth, T in frames:
            m.integrate(depth, T, intr)
        states.append(m.state_dict())
    for k, v in states[0].items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(v, states[1][k])
        else:
            assert v == states[1][k]


def _map_with_parallel_thresholds(monkeypatch, minimum, frames, intr, cfg):
    """Map ``frames`` with every parallel-or-serial switch of the integrator at ``minimum``."""
    from pdcmap.mapping import integrator

    monkeypatch.setattr(integrator, "PARALLEL_MIN_FREE_BLOCKS", minimum)
    monkeypatch.setattr(integrator, "PARALLEL_MIN_LOOKUPS", minimum)
    monkeypatch.setattr(integrator, "PARALLEL_MIN_OCTANTS", minimum)
    m = OccupancyMap(cfg)
    m.free_volume(0.03)  # watched predicates: bulk free and block updates keep them up to date
    stats = [m.integrate(depth, T, intr) for depth, T in frames]
    return m, stats


def test_parallel_and_serial_kernels_give_the_same_map(monkeypatch):
    """Bulk free over existing blocks (parallel over blocks), the block look-up and the
    octant classification: their parallel and serial forms build identical maps."""
    scene, intr, frames = sequence(6, width=160, height=120)
    # The room seen again from farther back: free space over the blocks mapped before.
    frames = frames + [(d, T) for d, T in frames[:3]]
    cfg = MapConfig(voxel_size=0.04, map_size=10.24, origin=(-5.12, -5.12, -4.0))
    par, s_par = _map_with_parallel_thresholds(monkeypatch, 1, frames, intr, cfg)
    ser, s_ser = _map_with_parallel_thresholds(monkeypatch, 1 << 40, frames, intr, cfg)
    assert s_par == s_ser
    assert sum(s["free_octants"] for s in s_par[6:]) > 0
    a, b = par.state_dict(), ser.state_dict()
    assert a.keys() == b.keys()
    for k, v in a.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(v, b[k], err_msg=k)
        else:
            assert v == b[k]
    for p in (0.0004, 0.03):
        assert par.free_volume(p) == ser.free_volume(p)
    assert par.occupied_volume() == ser.occupied_volume()
    for part_a, part_b in zip(par._tree.arrays().changes, ser._tree.arrays().changes):
        np.testing.assert_array_equal(part_a, part_b)


def test_sorted_octants_match_their_labels():
    from pdcmap.mapping.integrator import FREE, FREE_COUNTED, FRONT, SPLIT, _sort_octants, children_of

    rng = np.random.default_rng(2)
    coords = rng.integers(0, 500, (1000, 3)).astype(np.int32)
    codes = rng.integers(0, 5, 1000).astype(np.int8)
    free, free_counted, split, front, children = _sort_octants(coords, codes, True)
    is_split = (codes == SPLIT) | (codes == FRONT)
    is_free = (codes == FREE) | (codes == FREE_COUNTED)
    np.testing.assert_array_equal(free, coords[is_free])
    np.testing.assert_array_equal(free_counted, codes[is_free] == FREE_COUNTED)
    np.testing.assert_array_equal(split, coords[is_split])
    np.testing.assert_array_equal(front, codes[is_split] == FRONT)
    np.testing.assert_array_equal(children, children_of(coords[is_split]))
    assert _sort_octants(coords, codes, False)[4].shape == (0, 3)
