"""The five fusion strategies of DESIGN §3.6 on hand-made frames."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.fusion import (
    STRATEGIES,
    FusionConfig,
    fuse,
    model_sigma,
    parse_strategies,
)
from pdcmap.mapping.config import interiornet, tum

NAN = np.nan
SENSOR = interiornet()  # sigma(z) = clamp(0.0016 z^2, 0.005, 0.02)
# The paper's free-only rule (no margin); the project default adds a 1 sigma margin.
PAPER = FusionConfig(free_only_margin_sigmas=0.0)

# 2 x 4 frame. Raw: valid 2 m, 3 m; holes as 0, NaN, 0, 0, NaN, -1.
RAW = np.array([[2.0, 0.0, NAN, 3.0], [0.0, 0.0, NAN, -1.0]], np.float32)
# Completion: depth everywhere except one pixel the network left empty (0).
COMPLETED = np.array([[2.1, 4.0, 1.0, 3.2], [2.5, 0.0, 5.0, 3.0]], np.float32)
# Network sigma: at 4 m sigma(z) = 0.0256 -> clamp 0.02, 2x = 0.04; at 1 m 0.005 -> 0.01;
# at 2.5 m 0.01 -> 0.02; at 5 m 0.02 -> 0.04; at 3 m 0.0144 -> 0.0288.
SIGMA = np.array([[0.01, 0.05, 0.009, 0.02], [0.03, 0.2, 0.039, 0.03]], np.float32)


def quad(z):
    return np.clip(0.0016 * np.float64(z) ** 2, 0.005, 0.02)


def test_model_sigma_is_the_maps_quadratic_model():
    s = model_sigma(RAW, SENSOR)
    assert s[0, 0] == pytest.approx(quad(2.0)) and s[0, 3] == pytest.approx(quad(3.0))
    assert np.all(s[~(np.nan_to_num(RAW) > 0)] == 0)
    # TUM preset clamps differently: 0.0025 * 1^2 -> 0.0098.
    assert model_sigma(np.array([[1.0]], np.float32), tum())[0, 0] == pytest.approx(0.0098)


def test_R_is_raw_depth_with_the_sensor_model():
    f = fuse("R", RAW, sensor=SENSOR)
    np.testing.assert_array_equal(f.depth, [[2, 0, 0, 3], [0, 0, 0, 0]])
    assert f.depth.dtype == np.float32
    assert f.sigma is None and f.free_only is None  # map's own quadratic sigma
    # R ignores any completion given.
    g = fuse("R", RAW, COMPLETED, SIGMA, sensor=SENSOR)
    np.testing.assert_array_equal(g.depth, f.depth)


def test_C_uses_completion_everywhere_with_network_sigma_and_free_only_rule():
    f = fuse("C", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=PAPER)
    expected_depth = COMPLETED.copy()
    np.testing.assert_allclose(f.depth, expected_depth)
    np.testing.assert_allclose(f.sigma[COMPLETED > 0], SIGMA[COMPLETED > 0])
    assert f.sigma[1, 1] == 0  # no completed depth there
    limit = 2 * quad(COMPLETED)
    expected_free = (SIGMA > limit) & (COMPLETED > 0)
    np.testing.assert_array_equal(f.free_only, expected_free)
    # Hand check: (0,1) 0.05 > 0.04 yes; (0,2) 0.009 < 0.01 no; (1,0) 0.03 > 0.02 yes;
    # (1,2) 0.039 < 0.04 no; (1,3) 0.03 > 0.0288 yes; (0,0) 0.01 < 0.0141 no.
    np.testing.assert_array_equal(f.free_only, [[False, True, False, False], [True, False, False, True]])


def test_RC_quadratic_fills_holes_with_completion_and_quadratic_sigma():
    f = fuse("RC-quadratic", RAW, COMPLETED, SIGMA, sensor=SENSOR)
    np.testing.assert_allclose(f.depth, [[2.0, 4.0, 1.0, 3.0], [2.5, 0.0, 5.0, 3.0]])
    assert f.sigma is None and f.free_only is None
    # The network sigma is not needed.
    g = fuse("RC-quadratic", RAW, COMPLETED, None, sensor=SENSOR)
    np.testing.assert_array_equal(g.depth, f.depth)


def test_RC_maxdepth_fills_every_hole_with_8m_and_three_sigma_8m():
    f = fuse("RC-maxdepth", RAW, sensor=SENSOR)
    np.testing.assert_allclose(f.depth, [[2.0, 8.0, 8.0, 3.0], [8.0, 8.0, 8.0, 8.0]])
    np.testing.assert_allclose(f.sigma[0, [0, 3]], [quad(2.0), quad(3.0)], rtol=1e-6)
    hole = ~(np.nan_to_num(RAW) > 0)
    np.testing.assert_allclose(f.sigma[hole], 8.0 / 3.0, rtol=1e-6)
    assert f.free_only is None
    g = fuse("RC-maxdepth", RAW, sensor=SENSOR, config=FusionConfig(max_depth_fill_m=6.0,
                                                                        max_depth_three_sigma_m=3.0))
    np.testing.assert_allclose(g.depth[hole], 6.0)
    np.testing.assert_allclose(g.sigma[hole], 1.0)


def test_RC_ours_keeps_raw_with_quadratic_sigma_and_fills_holes_with_network():
    f = fuse("RC", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=PAPER)
    np.testing.assert_allclose(f.depth, [[2.0, 4.0, 1.0, 3.0], [2.5, 0.0, 5.0, 3.0]])
    # Raw pixels: quadratic sigma of the *raw* depth, not the network's.
    assert f.sigma[0, 0] == pytest.approx(quad(2.0))
    assert f.sigma[0, 3] == pytest.approx(quad(3.0))
    # Filled pixels: the network sigma.
    np.testing.assert_allclose(f.sigma[[0, 0, 1, 1, 1], [1, 2, 0, 2, 3]], SIGMA[[0, 0, 1, 1, 1], [1, 2, 0, 2, 3]])
    assert f.sigma[1, 1] == 0 and f.depth[1, 1] == 0
    # Free-only only among filled pixels: raw pixel (0,3) with sigma 0.02 < 0.0288 and
    # (0,0) are never free-only even though the network was unsure there.
    np.testing.assert_array_equal(f.free_only, [[False, True, False, False], [True, False, False, True]])
    assert not f.free_only[~(np.nan_to_num(RAW) <= 0)].any()


def test_free_only_factor_is_configurable():
    strict = fuse("RC", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=FusionConfig(free_only_factor=1.0, free_only_margin_sigmas=0.0))
    loose = fuse("RC", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=FusionConfig(free_only_factor=3.0, free_only_margin_sigmas=0.0))
    default = fuse("RC", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=PAPER)
    assert strict.free_only.sum() > default.free_only.sum() > loose.free_only.sum()
    # factor 3: only (0,1) 0.05 > 0.06? no; (1,0) 0.03 > 0.03? no; (1,3) 0.03 > 0.0432? no.
    assert loose.free_only.sum() == 0
    off = fuse("C", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=FusionConfig(free_only_factor=float("inf")))
    assert off.free_only is None


def test_bad_completion_inputs():
    with pytest.raises(DataError, match="mismatched resolutions"):
        fuse("RC", RAW, COMPLETED[:, :3], SIGMA[:, :3], sensor=SENSOR)
    with pytest.raises(DataError, match="required"):
        fuse("C", RAW, None, None, sensor=SENSOR)
    with pytest.raises(DataError, match="network sigma"):
        fuse("RC", RAW, COMPLETED, None, sensor=SENSOR)
    # Non-positive or NaN sigma: the pixel is not integrated rather than given sigma 0.
    bad = SIGMA.copy()
    bad[0, 1] = 0.0
    bad[1, 0] = np.nan
    f = fuse("RC", RAW, COMPLETED, bad, sensor=SENSOR, config=PAPER)
    assert f.depth[0, 1] == 0 and f.depth[1, 0] == 0


def test_every_strategy_by_name():
    for name in STRATEGIES:
        f = fuse(name, RAW, COMPLETED, SIGMA, sensor=SENSOR)
        assert f.depth.shape == RAW.shape and f.depth.dtype == np.float32
        assert np.all(np.isfinite(f.depth)) and np.all(f.depth >= 0)
        if f.sigma is not None:
            assert np.all(f.sigma[f.depth > 0] > 0)
        kw = f.integrate_kwargs()
        assert set(kw) == {"depth", "sigma", "free_only"}
    with pytest.raises(ConfigError, match="unknown fusion strategy"):
        fuse("RC-best", RAW, COMPLETED, SIGMA, sensor=SENSOR)


def test_parse_strategies():
    assert parse_strategies("R, C,RC-quadratic,RC-maxdepth,RC") == list(STRATEGIES)
    with pytest.raises(ConfigError, match="unknown"):
        parse_strategies("R,X")
    with pytest.raises(ConfigError, match="twice"):
        parse_strategies("R,R")
    with pytest.raises(ConfigError):
        parse_strategies("")


def test_free_only_margin_pulls_uncertain_completions_towards_the_camera():
    cfg = FusionConfig(free_only_margin_sigmas=1.0)
    paper = FusionConfig(free_only_margin_sigmas=0.0)
    assert FusionConfig().free_only_margin_sigmas == 1.0  # the project's default
    base = fuse("RC", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=paper)
    f = fuse("RC", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=cfg)
    fo = base.free_only
    # Free-only pixels: depth z - 1 sigma and the sensor model's sigma there.
    np.testing.assert_allclose(f.depth[fo], COMPLETED[fo] - SIGMA[fo], rtol=1e-6)
    np.testing.assert_allclose(f.sigma[fo], quad(COMPLETED[fo] - SIGMA[fo]), rtol=1e-5)
    np.testing.assert_array_equal(f.free_only, fo)
    # Everything else is untouched.
    np.testing.assert_array_equal(f.depth[~fo], base.depth[~fo])
    np.testing.assert_array_equal(f.sigma[~fo], base.sigma[~fo])
    # A margin larger than the depth leaves the pixel out.
    g = fuse("C", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=FusionConfig(free_only_margin_sigmas=1000.0))
    assert np.all(g.depth[fuse("C", RAW, COMPLETED, SIGMA, sensor=SENSOR, config=paper).free_only] == 0)
    with pytest.raises(ConfigError):
        FusionConfig(free_only_margin_sigmas=-1.0)


def test_default_margin_stops_a_repeated_overshoot_carving_through_a_wall():
    """A completion that guesses a wall 0.3 m too far in every frame (sigma 0.5 m, so
    free-space-only) carves free space behind the wall with the paper's rule, because
    the map averages the repeated free updates; the default 1 sigma margin does not."""
    from pdcmap.data.frame import Intrinsics
    from pdcmap.mapping import OccupancyMap
    from pdcmap.mapping.config import MapConfig

    intr = Intrinsics(fx=20.0, fy=20.0, cx=7.5, cy=5.5, width=16, height=12)
    raw = np.zeros((12, 16), np.float32)  # the sensor sees almost nothing (e.g. beyond its range) ...
    raw[0, 0] = 2.0  # ... but a corner (a frame with no raw depth at all is not completed)
    completed = np.full((12, 16), 2.3, np.float32)  # the wall is really at z = 2.0 m
    sigma = np.full((12, 16), 0.5, np.float32)
    behind_wall = np.array([[0.0, 0.0, 2.15]])
    in_front = np.array([[0.0, 0.0, 0.8]])

    def map_with(config):
        m = OccupancyMap(MapConfig(voxel_size=0.05, map_size=6.4, origin=(-3.2, -3.2, -1.0),
                                   sensor=SENSOR))
        for _ in range(25):
            f = fuse("RC", raw, completed, sigma, sensor=SENSOR, config=config)
            assert f.free_only is not None and f.free_only.sum() == raw.size - 1
            m.integrate(f.depth, np.eye(4), intr, sigma=f.sigma, free_only=f.free_only)
        return m

    free = np.log(0.0004 / 0.9996)  # DESIGN §3.7: free in an evaluated map below p = 0.04 %
    paper, default = map_with(PAPER), map_with(FusionConfig())
    assert paper.log_odds(behind_wall)[0] < free  # false free space behind the wall
    assert not default.log_odds(behind_wall)[0] < free
    assert default.log_odds(in_front)[0] < free  # free space in front is still found


def test_stop_at_surfaces_pulls_free_only_pixels_in_front_of_known_surfaces():
    from pdcmap.evaluation.fusion import FusedFrame, stop_at_surfaces

    depth = np.array([[5.0, 5.0, 1.5, 5.0]], np.float32)
    sigma = np.array([[1.0, 1.0, 1.0, 0.01]], np.float32)
    free_only = np.array([[True, True, True, False]])
    surface = np.array([[2.0, np.inf, 2.0, 2.0]], np.float32)
    out = stop_at_surfaces(FusedFrame(depth, sigma, free_only), surface, SENSOR, voxel_size=0.05)
    limit = 2.0 - 0.05 - 3 * quad(np.float32(2.0))
    np.testing.assert_allclose(out.depth[0, 0], limit, rtol=1e-6)
    np.testing.assert_allclose(out.sigma[0, 0], quad(np.float32(limit)), rtol=1e-5)
    # No surface on the ray, a ray ending before the surface, a pixel that is not
    # free-space-only: unchanged.
    np.testing.assert_array_equal(out.depth[0, 1:], depth[0, 1:])
    np.testing.assert_array_equal(out.sigma[0, 1:], sigma[0, 1:])
    np.testing.assert_array_equal(out.free_only, free_only)
    # A surface right at the camera leaves nothing to integrate.
    out = stop_at_surfaces(FusedFrame(depth, sigma, free_only), np.full((1, 4), 0.01, np.float32),
                           SENSOR, voxel_size=0.05)
    assert out.depth[0, 0] == 0 and not out.free_only[0, 0]


@pytest.mark.parametrize("strategy", ["C", "RC-quadratic", "RC-maxdepth", "RC"])
def test_a_frame_without_raw_depth_is_integrated_as_R(strategy):
    # No measurement at all: no completion or fill is trusted, nothing is integrated.
    from pdcmap.evaluation.fusion import fuse

    raw = np.zeros((6, 8), np.float32)
    raw[0, 0] = np.nan
    completed = np.full((6, 8), 2.0, np.float32)
    sigma = np.full((6, 8), 0.01, np.float32)
    fused = fuse(strategy, raw, completed, sigma, sensor=interiornet())
    assert not np.any(fused.depth > 0)
