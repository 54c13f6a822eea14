"""Correct / incorrect free space (DESIGN §3.7) against a brute-force dense count."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pdcmap.errors import ConfigError
from pdcmap.evaluation.compare import (
    FREE_PROB_EVALUATED,
    FREE_PROB_REFERENCE,
    FreeSpaceTracker,
    compare_free_space,
    free_intervals,
    free_space_breakdown,
    free_volume_m3,
    morton_encode,
    prob_to_log_odds,
    reference_intervals,
)


def random_octree_leaves(rng: np.random.Generator, size: int, split_p: float = 0.6):
    """A random partition of a ``size``^3 cube into aligned power-of-two cubes."""
    coords, sizes = [], []

    def split(c, s):
        if s > 1 and rng.random() < split_p:
            h = s // 2
            for dx in (0, h):
                for dy in (0, h):
                    for dz in (0, h):
                        split((c[0] + dx, c[1] + dy, c[2] + dz), h)
        else:
            coords.append(c)
            sizes.append(s)

    split((0, 0, 0), size)
    n = len(sizes)
    o = rng.choice([-20.0, -8.0, -7.9, -5.0, -3.0, 0.0, 4.0], size=n).astype(np.float32)
    observed = rng.random(n) < 0.85
    return SimpleNamespace(coords=np.array(coords, dtype=np.int64), size=np.array(sizes, dtype=np.int64),
                           log_odds=o, observed=observed)


def dense(leaves, size):
    o = np.zeros((size,) * 3, np.float32)
    seen = np.zeros((size,) * 3, bool)
    for (x, y, z), s, v, ob in zip(leaves.coords, leaves.size, leaves.log_odds, leaves.observed):
        o[x:x + s, y:y + s, z:z + s] = v
        seen[x:x + s, y:y + s, z:z + s] = ob
    return o, seen


class FakeMap:
    def __init__(self, leaves, voxel_size=0.05, origin=(0.0, 0.0, 0.0)):
        self._leaves = leaves
        self.voxel_size = voxel_size
        self.origin = np.array(origin)

    def leaves(self):
        return self._leaves


def test_thresholds_match_design():
    assert prob_to_log_odds(FREE_PROB_EVALUATED) == pytest.approx(-7.8236, abs=1e-3)
    assert prob_to_log_odds(FREE_PROB_REFERENCE) == pytest.approx(-3.4761, abs=1e-3)
    with pytest.raises(ConfigError):
        prob_to_log_odds(1.5)


def test_morton_code_makes_aligned_cubes_contiguous():
    rng = np.random.default_rng(1)
    for s in (1, 2, 4, 8):
        corner = rng.integers(0, 16, size=3) * s
        offs = np.stack(np.meshgrid(*[np.arange(s)] * 3, indexing="ij"), -1).reshape(-1, 3)
        codes = np.sort(morton_encode(corner + offs))
        start = morton_encode(corner[None])[0]
        np.testing.assert_array_equal(codes, np.arange(start, start + s ** 3))


@pytest.mark.parametrize("seed", range(6))
def test_compare_matches_brute_force_with_coarse_cells(seed):
    rng = np.random.default_rng(seed)
    size, vs = 32, 0.05
    ev = random_octree_leaves(rng, size)
    ref = random_octree_leaves(rng, size)
    assert ev.size.max() > 1 and ref.size.max() > 1  # coarse cells present
    result = compare_free_space(FakeMap(ev, vs), FakeMap(ref, vs))

    o_e, s_e = dense(ev, size)
    o_r, s_r = dense(ref, size)
    free_e = s_e & (o_e < prob_to_log_odds(FREE_PROB_EVALUATED))
    free_r = s_r & (o_r < prob_to_log_odds(FREE_PROB_REFERENCE))
    v3 = vs ** 3
    assert result.correct_free_m3 == pytest.approx((free_e & free_r).sum() * v3, rel=1e-12)
    assert result.incorrect_free_m3 == pytest.approx((free_e & ~free_r).sum() * v3, rel=1e-12)
    assert result.evaluated_free_m3 == pytest.approx(free_e.sum() * v3, rel=1e-12)
    assert result.reference_free_m3 == pytest.approx(free_r.sum() * v3, rel=1e-12)
    assert free_volume_m3(FakeMap(ev, vs)) == pytest.approx(free_e.sum() * v3, rel=1e-12)
    # Reusing the reference intervals gives the same numbers.
    again = compare_free_space(FakeMap(ev, vs), reference_intervals(FakeMap(ref, vs)), voxel_size=vs)
    assert again == result


def test_compare_with_negative_coordinates_shifts_consistently():
    rng = np.random.default_rng(7)
    ev, ref = random_octree_leaves(rng, 16), random_octree_leaves(rng, 16)
    base = compare_free_space(FakeMap(ev), FakeMap(ref))
    for leaves in (ev, ref):
        leaves.coords = leaves.coords - 64
    shifted = compare_free_space(FakeMap(ev), FakeMap(ref))
    assert shifted == base


def test_identical_maps_have_no_incorrect_free_space_only_when_thresholds_agree():
    leaves = SimpleNamespace(coords=np.array([[0, 0, 0], [8, 0, 0]]), size=np.array([8, 8]),
                             log_odds=np.array([-10.0, -5.0], np.float32), observed=np.array([True, True]))
    m = FakeMap(leaves, voxel_size=0.1)
    r = compare_free_space(m, m)
    # -10 is free in both; -5 is free only in the reference (not below -7.82).
    assert r.correct_free_m3 == pytest.approx(512 * 1e-3)
    assert r.incorrect_free_m3 == 0.0
    assert r.reference_free_m3 == pytest.approx(1024 * 1e-3)


def test_unobserved_reference_counts_as_incorrect():
    ev = SimpleNamespace(coords=np.array([[0, 0, 0]]), size=np.array([4]),
                         log_odds=np.array([-50.0], np.float32), observed=np.array([True]))
    ref = SimpleNamespace(coords=np.array([[0, 0, 0], [2, 0, 0]]), size=np.array([2, 2]),
                          log_odds=np.array([-50.0, -50.0], np.float32), observed=np.array([True, False]))
    r = compare_free_space(FakeMap(ev, 1.0), FakeMap(ref, 1.0))
    assert r.correct_free_m3 == 8.0
    assert r.incorrect_free_m3 == 56.0


def test_mismatched_grids_are_rejected():
    leaves = random_octree_leaves(np.random.default_rng(0), 8)
    with pytest.raises(ConfigError, match="voxel size"):
        compare_free_space(FakeMap(leaves, 0.05), FakeMap(leaves, 0.02))
    with pytest.raises(ConfigError, match="origin"):
        compare_free_space(FakeMap(leaves, 0.05), FakeMap(leaves, 0.05, origin=(0.01, 0, 0)))


def test_misaligned_leaves_are_rejected():
    bad = SimpleNamespace(coords=np.array([[1, 0, 0]]), size=np.array([2]),
                          log_odds=np.array([-50.0], np.float32), observed=np.array([True]))
    with pytest.raises(ValueError, match="aligned"):
        free_intervals(bad, -7.8, 0.1)


def test_real_maps_match_a_dense_count(tmp_path):
    """OccupancyMap leaves (with coarse cells) against its own dense resampling."""
    from _eval_scene import OracleCompletion, map_config, room_sequence

    from pdcmap.evaluation.runner import GROUND_TRUTH, SequenceMapper

    cfg = map_config(voxel_size=0.05)
    run = SequenceMapper(room_sequence(6), [GROUND_TRUTH, "R", "RC-maxdepth"], cfg, tmp_path,
                         completion=OracleCompletion(), volume_every=0, progress=False).run()
    ref = run.maps[GROUND_TRUTH]
    lo = ref.origin
    hi = ref.origin + ref.size_voxels * ref.voxel_size
    o_r, s_r, _ = ref.dense_grid(lo, hi)
    free_r = s_r & (o_r < prob_to_log_odds(FREE_PROB_REFERENCE))
    coarse_seen = False
    for name in ("R", "RC-maxdepth"):
        m = run.maps[name]
        coarse_seen |= bool((m.leaves().size > 1).any())
        o_e, s_e, _ = m.dense_grid(lo, hi)
        free_e = s_e & (o_e < prob_to_log_odds(FREE_PROB_EVALUATED))
        r = compare_free_space(m, ref)
        v3 = m.voxel_size ** 3
        assert r.correct_free_m3 == pytest.approx((free_e & free_r).sum() * v3, rel=1e-9)
        assert r.incorrect_free_m3 == pytest.approx((free_e & ~free_r).sum() * v3, rel=1e-9)
        assert r.evaluated_free_m3 == pytest.approx(m.free_volume(FREE_PROB_EVALUATED), rel=1e-9)
    assert coarse_seen


@pytest.mark.parametrize("seed", range(4))
def test_free_space_breakdown_matches_brute_force(seed):
    """Free space of one map split by the other's state: free / occupied / neither / unknown."""
    rng = np.random.default_rng(100 + seed)
    size, vs = 32, 0.05

    def deep():  # a partition of many leaves, so that every part is present
        while len((leaves := random_octree_leaves(rng, size, 0.9)).size) < 50:
            pass
        return leaves

    ev, ref = deep(), deep()
    o_e, s_e = dense(ev, size)
    o_r, s_r = dense(ref, size)
    if seed % 2:  # negative coordinates take the same shift path as compare_free_space
        for leaves in (ev, ref):
            leaves.coords = leaves.coords - 32
    b = free_space_breakdown(FakeMap(ev, vs), FakeMap(ref, vs))
    free_e = s_e & (o_e < prob_to_log_odds(FREE_PROB_EVALUATED))
    free_r = s_r & (o_r < prob_to_log_odds(FREE_PROB_REFERENCE))
    v3 = vs ** 3
    assert b.correct_free_m3 == pytest.approx((free_e & free_r).sum() * v3, rel=1e-12)
    assert b.free_in_occupied_m3 == pytest.approx((free_e & s_r & (o_r > 0)).sum() * v3, rel=1e-12)
    assert b.free_in_uncertain_m3 == pytest.approx((free_e & s_r & (o_r <= 0) & ~free_r).sum() * v3, rel=1e-12)
    assert b.free_in_unknown_m3 == pytest.approx((free_e & ~s_r).sum() * v3, rel=1e-12)
    assert b.free_in_occupied_m3 > 0 and b.free_in_uncertain_m3 > 0 and b.free_in_unknown_m3 > 0
    assert b.reference_observed_m3 == pytest.approx(s_r.sum() * v3, rel=1e-12)
    parts = b.correct_free_m3 + b.free_in_occupied_m3 + b.free_in_uncertain_m3 + b.free_in_unknown_m3
    assert parts == pytest.approx(b.evaluated_free_m3, rel=1e-12)
    # The protocol's incorrect free space is the three wrong-or-unknown parts together.
    r = compare_free_space(FakeMap(ev, vs), FakeMap(ref, vs))
    assert r.incorrect_free_m3 == pytest.approx(parts - b.correct_free_m3, rel=1e-12)


def test_tracker_equals_the_full_comparison_after_every_frame(tmp_path):
    """FreeSpaceTracker (incremental) gives compare_free_space's numbers bit for bit,
    frame after frame."""
    from _eval_scene import OracleCompletion, map_config, room_sequence

    from pdcmap.evaluation.runner import GROUND_TRUTH, SequenceMapper

    cfg = map_config(voxel_size=0.05)
    tracks = [GROUND_TRUTH, "R", "RC-maxdepth"]
    trackers, correct = {}, []

    def check(i, frame, maps, extra):
        for name in tracks[1:]:
            if name not in trackers:
                trackers[name] = FreeSpaceTracker(maps[name], maps[GROUND_TRUTH])
            got = trackers[name].comparison()
            assert got == compare_free_space(maps[name], maps[GROUND_TRUTH]), (i, name)
            correct.append(got.correct_free_m3)

    SequenceMapper(room_sequence(6), tracks, cfg, tmp_path, completion=OracleCompletion(), volume_every=0,
                   progress=False, on_step=check).run()
    assert len(correct) == 12 and correct[-1] > 0 and correct[-1] >= correct[1]
