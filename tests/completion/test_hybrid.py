"""The ``hybrid`` completion method: the per-pixel choice between the geometry method and
the network, and its sigma, on hand-made frames (a stub network; one test loads the
shipped model by name)."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion.geometric import (END_WALL, FACING_WALL, FREE, MEASURED, PROVENANCE_NAMES, ROOM_PLANE,
                                         THIN, GeometryCompletion, upsample_provenance)
from pdcmap.completion.hybrid import (SOURCE_GEOMETRY, SOURCE_MEASURED, SOURCE_NETWORK, HybridCompletion,
                                      consistent, hybrid_sigma, hybrid_sources)
from pdcmap.completion.methods import complete_many, load_method, method_names
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.completion.sources import completion_method
from pdcmap.errors import ConfigError
from box_rooms import INTR, corridor_frame


class ConstantNetwork:
    """Stands in for the network: the same depth and sigma at every pixel."""

    def __init__(self, depth_m: float = 3.0, sigma_m: float = 0.5):
        self.depth_m, self.sigma_m = depth_m, sigma_m

    def complete(self, rgb, depth):
        shape = np.shape(depth)
        return np.full(shape, self.depth_m, np.float32), np.full(shape, self.sigma_m, np.float32)


def test_each_geometry_rule_picks_its_source():
    provenance = np.array([[MEASURED, THIN, ROOM_PLANE, END_WALL, FACING_WALL, FREE]], np.int8)
    # without a witness, the inferred (never measured) end wall yields to the network
    assert hybrid_sources(provenance).tolist() == [[SOURCE_MEASURED, SOURCE_GEOMETRY, SOURCE_GEOMETRY,
                                                    SOURCE_NETWORK, SOURCE_NETWORK, SOURCE_NETWORK]]
    # where the network agrees with it, the end wall is kept; agreement never turns a
    # guess (facing wall, free continuation) into geometry, nor a room plane into network
    agree = np.ones_like(provenance, dtype=bool)
    assert hybrid_sources(provenance, agree).tolist() == [[SOURCE_MEASURED, SOURCE_GEOMETRY, SOURCE_GEOMETRY,
                                                           SOURCE_GEOMETRY, SOURCE_NETWORK, SOURCE_NETWORK]]
    assert hybrid_sources(provenance, ~agree)[0, 2] == SOURCE_GEOMETRY
    assert set(PROVENANCE_NAMES) == {MEASURED, THIN, ROOM_PLANE, END_WALL, FACING_WALL, FREE}


def test_bad_provenance_is_named():
    with pytest.raises(ValueError, match=r"unknown provenance code\(s\) \[9\]"):
        hybrid_sources(np.array([[0, 9]]))
    with pytest.raises(ValueError, match="agree is"):
        hybrid_sources(np.zeros((2, 2), np.int8), np.zeros((3, 3), bool))


def test_two_estimates_agree_within_their_combined_sigma():
    # |5 - 2| = 3 against 2 * sqrt(1^2 + 1^2) = 2.83: apart; with sigmas 1.2: 3.39, together
    assert consistent(np.array([2.0]), np.array([1.0]), np.array([5.0]), np.array([1.0]))[0] == False  # noqa: E712
    assert consistent(np.array([2.0]), np.array([1.2]), np.array([5.0]), np.array([1.2]))[0] == True  # noqa: E712
    assert not consistent(np.array([2.0]), np.array([np.nan]), np.array([2.0]), np.array([1.0]))[0]


def test_provenance_upsamples_to_the_nearest_reduced_hole():
    coarse = np.array([[ROOM_PLANE, MEASURED], [FREE, MEASURED]], np.int8)
    hole = coarse != MEASURED
    full = upsample_provenance(coarse, hole, (4, 4), 2)
    assert full[:2, :2].tolist() == [[ROOM_PLANE] * 2] * 2
    assert full[2:, :2].tolist() == [[FREE] * 2] * 2
    # a full pixel whose block was measured takes the nearest reduced hole's rule
    assert full[0, 3] == ROOM_PLANE and full[3, 3] == FREE


def test_a_range_hole_takes_the_room_where_it_is_supported_and_the_network_where_geometry_guessed():
    T, truth, face, rgb, raw = corridor_frame()
    method = HybridCompletion(ConstantNetwork(3.0, 0.5))
    result = method.complete_detailed(rgb, raw, intrinsics=INTR, T_WC=T)
    geo = GeometryCompletion().complete_detailed(rgb, raw, intrinsics=INTR, T_WC=T)
    holes = raw == 0
    assert np.array_equal(result.geometry.provenance, geo.provenance)
    supported = holes & np.isin(geo.provenance, (THIN, ROOM_PLANE))
    guessed = holes & np.isin(geo.provenance, (FACING_WALL, FREE))
    assert supported.sum() > 100
    assert np.array_equal(result.depth[supported], geo.depth[supported])
    assert np.all(result.depth[guessed] == 3.0)
    assert np.all(result.source[~holes] == SOURCE_MEASURED)
    assert np.array_equal(result.depth[~holes], raw[~holes].astype(np.float32))
    # the room's planes are right: on supported pixels the hybrid is near the truth
    assert np.median(np.abs(result.depth - truth)[supported] / truth[supported]) < 0.02
    z, sigma = method.complete(rgb, raw, intrinsics=INTR, T_WC=T)
    assert np.array_equal(z, result.depth) and np.all(np.isfinite(sigma) & (sigma > 0))


def test_the_inferred_end_wall_is_kept_only_where_the_network_does_not_contradict_it():
    T, truth, face, rgb, raw = corridor_frame()
    end_wall = GeometryCompletion().complete_detailed(rgb, raw, intrinsics=INTR, T_WC=T).provenance == END_WALL
    assert end_wall.sum() > 200  # the corridor's far wall, never measured
    # a network near the truth agrees with the wall (about 8 m, sigma about 1 m) ...
    near_truth = HybridCompletion(ConstantNetwork(8.5, 0.5)).complete_detailed(rgb, raw, intrinsics=INTR, T_WC=T)
    assert np.all(near_truth.source[end_wall] == SOURCE_GEOMETRY)
    # ... one that sees a surface at 3 m (an object in front of the wall) overrules it
    object_ahead = HybridCompletion(ConstantNetwork(3.0, 0.3)).complete_detailed(rgb, raw, intrinsics=INTR, T_WC=T)
    assert np.all(object_ahead.source[end_wall] == SOURCE_NETWORK)
    assert np.all(object_ahead.depth[end_wall] == 3.0)
    # and its sigma says the two disagreed by about 5 m
    assert np.median(object_ahead.sigma[end_wall]) > 2.0 > np.median(near_truth.sigma[end_wall])


def test_sigma_follows_the_source_and_grows_with_disagreement():
    source = np.array([SOURCE_MEASURED, SOURCE_GEOMETRY, SOURCE_NETWORK, SOURCE_NETWORK])
    sg = np.array([0.01, 0.1, 0.1, 0.9])
    sn = np.array([0.7, 0.7, 0.7, 0.3])
    agree = hybrid_sigma(source, sg, sn, np.full(4, 2.0), np.full(4, 2.0))
    # a measurement keeps its own sigma; the network's is floored at the geometry's
    assert np.allclose(agree, [0.01, 0.1, 0.7, 0.9])
    apart = hybrid_sigma(source, sg, sn, np.full(4, 2.0), np.full(4, 5.0))
    assert apart[0] == pytest.approx(0.01)  # a measurement does not care what the estimates say
    # the chosen estimate takes the share s^2 / (s^2 + s_other^2) of the disagreement
    w_geo = 0.1**2 / (0.1**2 + 0.7**2)
    w_net = 0.7**2 / (0.7**2 + 0.1**2)
    assert apart[1] == pytest.approx(np.hypot(0.1, w_geo * 3.0), rel=1e-6)
    assert apart[2] == pytest.approx(np.hypot(0.7, w_net * 3.0), rel=1e-6)
    assert apart[3] == pytest.approx(np.hypot(0.9, 0.5 * 3.0), rel=1e-6)
    assert np.all(apart[1:] > agree[1:])


def test_hybrid_by_name_needs_the_camera_and_a_network():
    assert "hybrid" in method_names()
    T, truth, face, rgb, raw = corridor_frame()
    method = HybridCompletion(ConstantNetwork())
    with pytest.raises(ConfigError, match="'hybrid' needs the frame's intrinsics and T_WC"):
        method.complete(rgb, raw)
    with pytest.raises(ConfigError, match="intrinsics"):
        complete_many(method, [rgb], [raw], "hybrid")
    (z, s), = complete_many(method, [rgb], [raw], "hybrid", intrinsics=[INTR], poses=[T])
    assert z.shape == raw.shape and z.dtype == np.float32
    with pytest.raises(ConfigError, match="needs a network"):
        HybridCompletion(object())


def test_a_network_of_another_size_is_refused():
    class Wrong(ConstantNetwork):
        def complete(self, rgb, depth):
            return np.zeros((2, 2), np.float32), np.zeros((2, 2), np.float32)

    T, truth, face, rgb, raw = corridor_frame()
    with pytest.raises(ValueError, match="network returned"):
        HybridCompletion(Wrong()).complete(rgb, raw, intrinsics=INTR, T_WC=T)


def test_hybrid_by_name_wraps_the_shipped_network():
    method = load_method(" Hybrid ")
    assert isinstance(method, HybridCompletion) and isinstance(method.network, CompletionPipeline)
    source = completion_method("hybrid")
    assert source.method == "hybrid" and source.checkpoint == "default"
    assert source.description == "hybrid:default"
