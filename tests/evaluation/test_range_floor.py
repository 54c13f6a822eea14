"""The range floor (pdcmap.evaluation.fusion.mark_range_floor / apply_range_floor and
frame_fusion.near_range_seen_free): hole pixels the beyond-range classifier calls far
carve to the sensor's range, but only where the sensor itself has seen the first
near-range metres of their rays empty."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.data.frame import Intrinsics
from pdcmap.errors import ConfigError
from pdcmap.evaluation.frame_fusion import integrate_fused, near_range_seen_free, range_floor_source
from pdcmap.evaluation.fusion import (FusedFrame, FusionConfig, apply_range_floor, fuse, map_config_for_fusion,
                                      mark_range_floor)
from pdcmap.mapping import OccupancyMap
from pdcmap.mapping.config import MapConfig, interiornet

SENSOR = interiornet()
INTR = Intrinsics(fx=20.0, fy=20.0, cx=7.5, cy=5.5, width=16, height=12)
FREE = np.log(0.0004 / 0.9996)  # DESIGN 3.7: free in an evaluated map
#: Rows 8-11 measure a floor at 6 m (so the frame's range is 6 m); the rest are holes.
MEASURED_ROWS = slice(8, 12)


def _frame():
    raw = np.zeros((12, 16), np.float32)
    raw[MEASURED_ROWS] = 6.0
    completed = np.where(raw > 0, raw, np.float32(5.0)).astype(np.float32)
    sigma = np.where(raw > 0, np.float32(0.06), np.float32(2.0)).astype(np.float32)  # 1 sigma margin: 3 m
    p = np.where(raw > 0, np.float32(0.0), np.float32(0.999)).astype(np.float32)
    return raw, completed, sigma, p


def _side_pose():
    """A camera 2 m to the left of the origin, 0.45 m ahead, looking along +x: its rays
    cross the first metre in front of the origin camera and end at a wall 6 m away (x = 4),
    never on the origin camera's rays within 10 m."""
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    T[:3, 3] = (-2.0, 0.0, 0.45)
    return T


def _map(config):
    return OccupancyMap(map_config_for_fusion(MapConfig(voxel_size=0.05, map_size=25.6, origin=(-12.8, -12.8, -3.0),
                                                        sensor=SENSOR), config))


def _hole_ray_point(z, row=2, col=8):
    """The world point at camera depth ``z`` on hole pixel (``row``, ``col``) of the origin camera."""
    return np.array([[(col - INTR.cx) / INTR.fx * z, (row - INTR.cy) / INTR.fy * z, z]])


def _seen_by(config, sensor_views=0, completion_views=0):
    """A map whose first metre in front of the origin camera was seen by ``sensor_views``
    raw frames, or carved by ``completion_views`` free-space-only frames, from the side."""
    m = _map(config)
    wall = np.full((12, 16), 6.0, np.float32)
    for _ in range(sensor_views):
        integrate_fused(m, fuse("R", wall, sensor=SENSOR, config=config), _side_pose(), INTR, config)
    for _ in range(completion_views):
        fused = FusedFrame(wall, np.full((12, 16), 0.02, np.float32), np.ones((12, 16), bool))
        integrate_fused(m, fused, _side_pose(), INTR, config)
    return m


def _after_three_views(config, m):
    raw, completed, sigma, p = _frame()
    for _ in range(3):
        integrate_fused(m, fuse("RC", raw, completed, sigma, sensor=SENSOR, config=config, beyond_range=p),
                        np.eye(4), INTR, config)
    return m


def test_far_holes_carve_to_the_range_where_the_sensor_saw_the_near_range_empty():
    """The side camera's raw frames saw the first metre of the origin camera's rays empty:
    the hole pixels called far are carved to 0.95 x 6 m, past their 1 sigma margin (3 m)."""
    config = FusionConfig()
    m = _seen_by(config, sensor_views=8)
    holes = _frame()[0] <= 0
    seen = near_range_seen_free(m, np.eye(4), INTR, holes, config.near_range_m)
    assert seen[holes].all() and not seen[~holes].any()
    floored = _after_three_views(config, m)
    assert floored.log_odds(_hole_ray_point(5.0))[0] < FREE
    assert not floored.log_odds(_hole_ray_point(5.95))[0] < FREE  # the floor stops short of the range
    without = _after_three_views(FusionConfig(range_floor=False), _seen_by(config, sensor_views=8))
    assert without.log_odds(_hole_ray_point(2.5))[0] < FREE
    assert not without.log_odds(_hole_ray_point(5.0))[0] < FREE


def test_no_floor_where_the_near_range_was_never_seen():
    """A surface nearer than the minimum range (a door frame at 0.4 m) reads as a hole and
    may look far; no measurement has passed through it, so nothing carves to the floor."""
    config = FusionConfig()
    m = _after_three_views(config, _map(config))
    assert not m.log_odds(_hole_ray_point(5.0))[0] < FREE
    assert m.log_odds(_hole_ray_point(2.5))[0] < FREE  # the margin's carve is kept


def test_sensor_evidence_after_the_completion_reached_the_bound_still_opens_the_floor():
    """As on the held-out gallery: completed views carve the near range first (every cell
    at the cap), then the side camera measures it with its upper rows while its lower rows
    are completed. Measured cells and cells with the completion's evidence alone share
    blocks; the map keeps them apart (it does not prune such a block to its maximum), so
    every hole pixel whose near range the sensor has now seen, row 7 included, gets the floor."""
    config = FusionConfig()
    m = _seen_by(config, completion_views=30)
    wall = np.full((12, 16), 6.0, np.float32)
    completed_rows = np.zeros((12, 16), bool)
    completed_rows[8:] = True
    for _ in range(4):
        integrate_fused(m, FusedFrame(wall, np.full((12, 16), 0.02, np.float32), completed_rows), _side_pose(), INTR,
                        config)
    holes = _frame()[0] <= 0
    assert near_range_seen_free(m, np.eye(4), INTR, holes, config.near_range_m)[holes].all()
    floored = _after_three_views(config, m)
    assert floored.log_odds(_hole_ray_point(5.0, row=7))[0] < FREE


def test_completion_evidence_does_not_count_as_the_near_range_seen():
    """Free space carved by completed pixels alone, however often, stays above what its
    free-only updates can give (their count x l_min), so it does not open the floor."""
    config = FusionConfig()
    m = _seen_by(config, completion_views=30)
    holes = _frame()[0] <= 0
    assert not near_range_seen_free(m, np.eye(4), INTR, holes, config.near_range_m).any()
    assert m.log_odds(_hole_ray_point(0.5))[0] < FREE  # free by the completion's evidence, but not seen
    assert not _after_three_views(config, m).log_odds(_hole_ray_point(5.0))[0] < FREE


def test_marks_only_free_only_holes_called_far_and_never_carves_less():
    raw, completed, sigma, p = _frame()
    p[0, 0] = 0.5  # not sure enough
    completed[1, 1], sigma[1, 1] = 8.0, 0.01  # a confident completion beyond range: a surface, not free-only
    config = FusionConfig()
    fused = fuse("RC", raw, completed, sigma, sensor=SENSOR, config=config, beyond_range=p)
    assert fused.range_floor_m == pytest.approx(0.95 * 6.0)
    expected = (raw <= 0) & fused.free_only
    expected[0, 0] = False
    assert not fused.free_only[1, 1] and np.array_equal(fused.range_floor, expected)
    everywhere = np.ones_like(fused.range_floor)
    out = apply_range_floor(fused, everywhere, SENSOR)
    assert out.range_floor is None
    assert np.allclose(out.depth[expected], 5.7) and out.free_only[expected].all()
    assert np.array_equal(out.depth[~expected], fused.depth[~expected])
    deep = FusedFrame(np.full((12, 16), 7.0, np.float32), fused.sigma, fused.free_only, fused.range_floor, 5.7)
    assert np.array_equal(apply_range_floor(deep, everywhere, SENSOR).depth, deep.depth)  # never less
    # nothing marked without a probability, with the floor off, under a rule without the
    # bound, or for a strategy without free-space-only pixels
    assert fuse("RC", raw, completed, sigma, sensor=SENSOR, config=config).range_floor is None
    for other in (FusionConfig(range_floor=False), FusionConfig(rule="margin")):
        assert fuse("RC", raw, completed, sigma, sensor=SENSOR, config=other, beyond_range=p).range_floor is None
    assert fuse("RC-quadratic", raw, completed, sigma, sensor=SENSOR, config=config,
                beyond_range=p).range_floor is None


def test_the_floor_follows_the_frames_range():
    """A range cut at 2 m (the protocol on real frames) gives a floor at 1.9 m."""
    raw, completed, sigma, p = _frame()
    raw[MEASURED_ROWS] = 2.0
    fused = fuse("RC", raw, completed, sigma, sensor=SENSOR, config=FusionConfig(), beyond_range=p)
    assert fused.range_floor_m == pytest.approx(1.9)


def test_bad_settings_and_images_are_refused():
    for bad in (dict(range_floor_probability=1.0), dict(range_floor_fraction=0.0), dict(near_range_m=-1.0)):
        with pytest.raises(ConfigError):
            FusionConfig(**bad)
    raw, completed, sigma, p = _frame()
    from pdcmap.errors import DataError

    with pytest.raises(DataError, match="beyond-range probability"):
        fuse("RC", raw, completed, sigma, sensor=SENSOR, config=FusionConfig(), beyond_range=p[:4])


def test_the_classifier_is_loaded_only_for_maps_that_use_it():
    assert range_floor_source(FusionConfig(), ["R", "RC-maxdepth"]) is None
    assert range_floor_source(FusionConfig(range_floor=False), ["RC"]) is None
    assert range_floor_source(FusionConfig(rule="margin"), ["RC"]) is None
    source = range_floor_source(FusionConfig(), ["R", "RC"])
    assert source is not None and source.description == "beyond-range:default"
