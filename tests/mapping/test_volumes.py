"""Incremental volumes (pdcmap.mapping.volumes) against full scans of the map."""

from __future__ import annotations

import numpy as np
import pytest

from mapscene import sequence
from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping import queries as q
from pdcmap.mapping.sensor_model import probability_to_log_odds
from pdcmap.mapping.volumes import ABOVE, BELOW, OverlapCounter, VolumeCounter, count_tiles

THR_EVAL = probability_to_log_odds(0.0004)
THR_REF = probability_to_log_odds(0.03)
PREDICATES = ((BELOW, THR_EVAL), (BELOW, THR_REF), (ABOVE, 0.0), (BELOW, np.inf))


def dense_hits(m: OccupancyMap, mode: int, threshold: float) -> np.ndarray:
    """Brute force: the predicate on every finest voxel of the cube."""
    n = m.size_voxels
    o, seen, _ = m.dense_grid(m.origin, m.origin + n * m.voxel_size)
    o = o.astype(np.float64)
    return seen & ((o < threshold) if mode == BELOW else (o > threshold))


def random_frames(seed: int, n: int):
    """A box-room orbit with noise, holes, random per-pixel sigma and free-space-only pixels."""
    scene, intr, frames = sequence(n, 96, 72)
    rng = np.random.default_rng(seed)
    out = []
    for depth, T in frames:
        valid = depth > 0
        noisy = (depth + rng.normal(0, 0.04, depth.shape) * valid).astype(np.float32)
        noisy[rng.random(depth.shape) < 0.1] = 0.0
        sigma = rng.uniform(0.005, 0.05, depth.shape).astype(np.float32) if rng.random() < 0.5 else None
        free_only = rng.random(depth.shape) < 0.3 if rng.random() < 0.5 else None
        out.append((depth, noisy, sigma, free_only, T))
    return intr, out


# Small saturation so that pruning happens, block scales that change inside the room.
CONFIGS = [
    MapConfig(voxel_size=0.05, map_size=6.4, saturated_free_log_odds=-25.0, scale_ratios=(0.25, 0.5, 1.0)),
    MapConfig(voxel_size=0.04, map_size=6.4, free_space_integration_level=0),
]


@pytest.mark.parametrize("config", CONFIGS)
def test_tracked_volumes_equal_full_scans_after_every_frame(config):
    intr, frames = random_frames(1, 10)
    ref, ev = OccupancyMap(config), OccupancyMap(config)
    both = OverlapCounter(ev._tree, BELOW, THR_EVAL, ref._tree, BELOW, THR_REF, count_b=True)
    scales = set()
    for i, (depth, noisy, sigma, free_only, T) in enumerate(frames):
        ref.integrate(depth, T, intr)
        ev.integrate(noisy, T, intr, sigma=sigma, free_only=free_only)
        for m in (ref, ev):
            for mode, thr in PREDICATES:
                assert m.volume_voxels(mode, thr) == q.volume_voxels(m._tree.arrays(), thr, mode), (i, mode, thr)
        free_ev, free_ref = dense_hits(ev, BELOW, THR_EVAL), dense_hits(ref, BELOW, THR_REF)
        assert both.voxels() == int((free_ev & free_ref).sum()), i
        assert both.voxels_a() == int(free_ev.sum()) and both.voxels_b() == int(free_ref.sum()), i
        t = ev._tree
        scales.update(t.bk_i[t.live_block_ids(), 3].tolist())
    assert both.voxels() > 0
    if config.free_space_integration_level:
        assert len(scales) >= 3  # the counts were checked on blocks of several scales


def test_counts_follow_each_frame_and_free_volume_is_exact():
    config = CONFIGS[0]
    intr, frames = random_frames(2, 6)
    m = OccupancyMap(config)
    late = None
    for i, (depth, noisy, sigma, free_only, T) in enumerate(frames):
        m.integrate(noisy, T, intr, sigma=sigma, free_only=free_only)
        if i == 3:
            late = VolumeCounter(m._tree, BELOW, THR_EVAL)  # starts with a full scan
        free = m.free_volume(0.0004)
        assert free == q.volume_voxels(m._tree.arrays(), THR_EVAL, 0) * m.voxel_size ** 3
        if late is not None:
            assert late.voxels() == m.volume_voxels(BELOW, THR_EVAL)
    # Per tile, the counts are those of the dense grid.
    side = m.size_voxels >> m._tree.tile_level
    tiles = np.arange(side ** 3)
    per_tile = count_tiles(m._tree, BELOW, THR_EVAL, tiles)[:, 0]
    e = 1 << m._tree.tile_level
    dense = dense_hits(m, BELOW, THR_EVAL).reshape(side, e, side, e, side, e).sum(axis=(1, 3, 5)).ravel()
    np.testing.assert_array_equal(per_tile, dense)


def test_only_changed_tiles_are_stamped():
    config = CONFIGS[0]
    intr, frames = random_frames(3, 3)
    m = OccupancyMap(config)
    depth, _, _, _, T = frames[0]
    m.integrate(depth, T, intr)
    stamp = m.change_stamp
    assert stamp == 1 and 0 < m.changed_tiles(0).size < m._tree.tile_stamp.size
    m.integrate(np.zeros_like(depth), T, intr)  # no valid pixel: nothing changes
    assert m.change_stamp == stamp + 1 and m.changed_tiles(stamp).size == 0
    # Every voxel whose value changed lies in a stamped tile.
    before = m.dense_grid(m.origin, m.origin + m.size_voxels * m.voxel_size)
    m.integrate(frames[1][0], frames[1][4], intr)
    after = m.dense_grid(m.origin, m.origin + m.size_voxels * m.voxel_size)
    changed = (before[0] != after[0]) | (before[1] != after[1])
    side = m.size_voxels >> m._tree.tile_level
    e = 1 << m._tree.tile_level
    touched = changed.reshape(side, e, side, e, side, e).any(axis=(1, 3, 5)).ravel()
    stamped = np.zeros(side ** 3, bool)
    stamped[m.changed_tiles(stamp + 1)] = True
    assert touched.any() and not (touched & ~stamped).any()


def test_overlap_needs_maps_of_one_size():
    a = OccupancyMap(MapConfig(voxel_size=0.05, map_size=3.2))
    b = OccupancyMap(MapConfig(voxel_size=0.05, map_size=6.4))
    with pytest.raises(ValueError, match="cannot be overlaid"):
        OverlapCounter(a._tree, BELOW, 0.0, b._tree, BELOW, 0.0)


def test_loaded_map_counts_from_scratch(tmp_path):
    config = CONFIGS[0]
    intr, frames = random_frames(4, 4)
    m = OccupancyMap(config)
    for depth, noisy, sigma, free_only, T in frames[:2]:
        m.integrate(noisy, T, intr, sigma=sigma, free_only=free_only)
    m.free_volume(0.0004)
    m.save(tmp_path / "m.pdcmap")
    loaded = OccupancyMap.load(tmp_path / "m.pdcmap")
    for depth, noisy, sigma, free_only, T in frames[2:]:
        m.integrate(noisy, T, intr, sigma=sigma, free_only=free_only)
        loaded.integrate(noisy, T, intr, sigma=sigma, free_only=free_only)
        assert loaded.free_volume(0.0004) == m.free_volume(0.0004)
        assert loaded.occupied_volume() == m.occupied_volume()


def test_flips_cover_every_voxel_whose_answer_changed():
    config = CONFIGS[0]
    intr, frames = random_frames(5, 4)
    m = OccupancyMap(config)
    tree = m._tree
    p = tree.watch(BELOW, THR_EVAL)
    assert tree.watch(BELOW, THR_EVAL) == p  # watched once
    side = m.size_voxels >> tree.tile_level
    e = 1 << tree.tile_level
    for depth, noisy, sigma, free_only, T in frames:
        before = dense_hits(m, BELOW, THR_EVAL)
        stamp = m.change_stamp
        m.integrate(noisy, T, intr, sigma=sigma, free_only=free_only)
        flipped = (dense_hits(m, BELOW, THR_EVAL) != before).reshape(side, e, side, e, side, e).any(axis=(1, 3, 5))
        stamped = tree.watch_flips[p] > stamp
        assert not (flipped.ravel() & ~stamped).any()
    assert stamped.sum() < stamped.size // 2  # and flips are far fewer than the tiles
