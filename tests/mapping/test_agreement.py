"""The multi-resolution map agrees with the dense reference integrator (issue 3).

A 4 x 3 x 2.5 m box room with three boxes at 2 cm, 30 frames of 320x240 with depth
dropouts, integrated by :class:`OccupancyMap` (with and without coarse free-space
integration) and by :class:`DenseReferenceMap` (every voxel on its own, scale 0).
"""

from __future__ import annotations

import numpy as np
import pytest
from mapscene import sequence

from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping.reference import DenseReferenceMap

VOXEL = 0.02
THRESHOLDS = (0.0004, 0.03)  # DESIGN §3.7: evaluated-map and reference-map free thresholds
BASE = MapConfig(voxel_size=VOXEL, map_size=5.12, origin=(-2.56, -2.56, -1.0))


@pytest.fixture(scope="module")
def room():
    scene, intr, frames = sequence(30)
    margin = 0.2  # > tau_max: voxels behind the walls get updates too
    lo = np.floor((np.array(scene.room_lo) - margin - BASE.origin_m) / VOXEL).astype(np.int64)
    hi = np.ceil((np.array(scene.room_hi) + margin - BASE.origin_m) / VOXEL).astype(np.int64)
    ref = DenseReferenceMap(BASE, lo, hi)
    for depth, T in frames:
        ref.integrate(depth, T, intr)
    return scene, intr, frames, ref


def _integrate(config, intr, frames):
    m = OccupancyMap(config)
    n_free = 0
    for depth, T in frames:
        n_free += m.integrate(depth, T, intr)["free_octants"]
    return m, n_free


@pytest.mark.parametrize("level, min_iou", [(1, 0.85), (0, 0.99)])
def test_multires_map_agrees_with_dense_reference(room, level, min_iou):
    scene, intr, frames, ref = room
    m, n_free = _integrate(BASE.with_(free_space_integration_level=level), intr, frames)
    if level:
        assert n_free > 100  # bulk free-space integration really ran
    else:
        assert n_free == 0
    box_lo = ref.origin_m + 0.5 * VOXEL
    box_hi = ref.origin_m + (np.array(ref.L.shape) - 0.5) * VOXEL
    o, obs, origin = m.dense_grid(box_lo, box_hi)
    assert o.shape == ref.L.shape
    np.testing.assert_allclose(origin, ref.origin_m, atol=1e-9)
    ref_o, ref_obs = ref.o, ref.observed
    for p in THRESHOLDS:
        v_map, v_ref = m.free_volume(p), ref.free_volume(p)
        assert v_ref > 10.0  # most of the room is seen
        assert abs(v_map - v_ref) <= 0.01 * v_ref, (p, v_map, v_ref)
        thr = np.log(p / (1 - p))
        free_map = obs & (o < thr)
        free_ref = ref_obs & (ref_o < thr)
        iou = (free_map & free_ref).sum() / (free_map | free_ref).sum()
        assert iou >= min_iou, (p, iou)
        # Nothing outside the reference box was observed free.
        assert abs(free_map.sum() * VOXEL ** 3 - v_map) < 1e-9
    occ_map, occ_ref = m.occupied_volume(), ref.occupied_volume()
    assert occ_ref > 1.0
    assert abs(occ_map - occ_ref) <= 0.03 * occ_ref, (occ_map, occ_ref)


def test_free_space_matches_the_true_geometry(room):
    """Sanity of the scene itself: confident free space lies inside the room, off the boxes."""
    scene, intr, frames, ref = room
    free = ref.observed & (ref.o < np.log(0.0004 / 0.9996))
    idx = np.argwhere(free)
    centres = ref.origin_m + (idx + 0.5) * VOXEL
    assert scene.inside(centres).mean() > 0.999
