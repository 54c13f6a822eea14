"""Sensor model and configuration against hand-computed values (DESIGN §3.1-3.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdcmap.config import from_dict, to_dict
from pdcmap.mapping import MapConfig, SensorConfig, presets, sensor_preset
from pdcmap.mapping import sensor_model as sm
from pdcmap.mapping.config import cube_voxels

L_MAX = 5.015


def test_sigma_quadratic_hand_values():
    z = np.array([1.0, 2.0, 3.0, 5.0])
    # 0.0016 z^2 = 0.0016, 0.0064, 0.0144, 0.04 -> clamped to [0.005, 0.02]
    np.testing.assert_allclose(sm.sigma_quadratic(z, 0.0016, 0.005, 0.02), [0.005, 0.0064, 0.0144, 0.02])


def test_sigma_linear_and_dispatch():
    s = SensorConfig(sigma_model="linear", k_sigma=0.01, sigma_min=0.005, sigma_max=0.03)
    np.testing.assert_allclose(sm.sigma_from_depth([0.2, 1.0, 2.5, 4.0], s), [0.005, 0.01, 0.025, 0.03])
    np.testing.assert_allclose(sm.sigma_from_depth([2.0], sensor_preset("tum")), [0.01])  # 0.0025 * 4


def test_tau_hand_values():
    s = sensor_preset("interiornet")
    # 0.026 z = 0.052, 0.104, 0.26 -> clamped to [0.06, 0.16]
    np.testing.assert_allclose(sm.tau([2.0, 4.0, 10.0], s), [0.06, 0.104, 0.16])
    np.testing.assert_allclose(sm.tau([2.0], sensor_preset("tum")), [0.1])


def test_inverse_sensor_model_hand_values():
    sigma, tau = 0.03, 0.1  # 3 sigma = 0.09, tau / 2 = 0.05
    d = np.array([-0.5, -0.09, -0.045, 0.0, 0.009, 0.05, 0.07, 0.0999, 0.1, 0.3])
    l = sm.inverse_sensor_model(d, sigma, tau, -L_MAX, L_MAX)
    flat = L_MAX * 0.05 / 0.09  # 2.786111...
    expected = [-L_MAX, -L_MAX, -L_MAX / 2, 0.0, L_MAX * 0.1, flat, flat, flat, np.nan, np.nan]
    np.testing.assert_allclose(l, expected, rtol=1e-12, atol=1e-12)
    assert math.isclose(flat, 2.7861111111, rel_tol=1e-9)


def test_inverse_sensor_model_clamps_before_tau_half():
    # 3 sigma = 0.015 < tau / 2 = 0.03: l reaches l_max at d = 3 sigma and stays there.
    l = sm.inverse_sensor_model(np.array([0.0075, 0.015, 0.02, 0.05]), 0.005, 0.06)
    np.testing.assert_allclose(l, [L_MAX / 2, L_MAX, L_MAX, L_MAX])


def test_signed_distance_is_along_the_ray():
    # A point at camera (0.3, 0.4, 1.2) (range 1.3) with the surface measured at z = 1.0.
    d = sm.signed_distance(1.2, 1.3, 1.0)
    assert math.isclose(float(d), 0.2 * 1.3 / 1.2)


def test_fusion_hand_values():
    L, w = sm.fuse(0.0, 0, -L_MAX)
    assert (L, w) == (-L_MAX, 1)
    L, w = sm.fuse(L, w, -L_MAX)
    assert (float(L), int(w)) == (-L_MAX, 2)
    assert math.isclose(L * w, -10.03)
    # At the cap the mean moves by 1/20 of the difference.
    L, w = sm.fuse(-L_MAX, 20, L_MAX)
    assert int(w) == 20 and math.isclose(float(L), (-L_MAX * 19 + L_MAX) / 20)


def test_numba_twins_agree_with_numpy():
    rng = np.random.default_rng(0)
    s = sensor_preset("interiornet")
    for z in rng.uniform(0.1, 12, 50):
        assert math.isclose(sm.sigma_nb(z, 0, s.k_sigma, s.sigma_min, s.sigma_max),
                            float(sm.sigma_from_depth(z, s)), rel_tol=1e-12)
        assert math.isclose(sm.sigma_nb(z, 1, 0.01, 0.005, 0.05), float(sm.sigma_linear(z, 0.01, 0.005, 0.05)))
        assert math.isclose(sm.tau_nb(z, s.k_tau, s.tau_min, s.tau_max), float(sm.tau(z, s)), rel_tol=1e-12)
    for d in rng.uniform(-0.3, 0.2, 200):
        sig, tau = 0.01, 0.12
        ref = float(sm.inverse_sensor_model(d, sig, tau))
        if np.isnan(ref):
            assert d >= tau
        else:
            assert math.isclose(sm.inverse_sensor_model_nb(d, sig, tau, -L_MAX, L_MAX), ref, abs_tol=1e-12)


def test_o_form_fusion_equals_mean_form():
    """The map stores o = L w; its update must equal the design's L update times w."""
    rng = np.random.default_rng(1)
    L, w, o, wo = 0.0, 0, 0.0, 0
    for l in rng.uniform(-L_MAX, L_MAX, 60):
        L, w = sm.fuse(L, w, l, 20)
        o, wo = sm.fuse_o_nb(o, wo, l, 20)
        assert wo == w
        assert math.isclose(o, float(L) * int(w), rel_tol=1e-9, abs_tol=1e-9)
    assert w == 20


def test_presets_hold_the_papers_values():
    inet, tum = presets["interiornet"](), presets["tum"]()
    assert (inet.k_sigma, inet.sigma_min, inet.sigma_max) == (0.0016, 0.005, 0.02)
    assert (inet.k_tau, inet.tau_min, inet.tau_max) == (0.026, 0.06, 0.16)
    assert (tum.k_sigma, tum.sigma_min, tum.sigma_max) == (0.0025, 0.0098, 0.0294)
    assert (tum.k_tau, tum.tau_min, tum.tau_max) == (0.05, 0.06, 0.16)
    for s in (inet, tum):
        assert (s.log_odds_min, s.log_odds_max, s.weight_max) == (-5.015, 5.015, 20)
    with pytest.raises(ValueError, match="unknown sensor preset"):
        sensor_preset("kinect")


def test_map_cube_rounding_and_origin():
    assert cube_voxels(15.0, 0.0146) == 1024  # the paper's 14.95 m map
    assert cube_voxels(15.0, 0.02) == 1024
    assert cube_voxels(15.0, 0.01) == 2048
    assert cube_voxels(0.1, 0.05) == 16
    c = MapConfig()
    assert c.size_voxels == 1024 and c.levels == 10
    np.testing.assert_allclose(c.origin_m, -0.5 * 1024 * 0.0146)
    c = MapConfig(voxel_size=0.05, map_size=8.0, origin=(-1, -2, -3))
    assert c.size_voxels == 256 and c.origin == (-1.0, -2.0, -3.0)
    assert MapConfig(free_space_integration_level=0).bulk_free_min_level > 30
    assert MapConfig(free_space_integration_level=1).bulk_free_min_level == 3
    assert MapConfig(free_space_integration_level=2).bulk_free_min_level == 4


@pytest.mark.parametrize("kwargs", [
    {"voxel_size": 0.0}, {"voxel_size": float("nan")}, {"map_size": -1.0},
    {"origin": (0.0, 1.0)}, {"near_plane": 5.0, "far_plane": 1.0}, {"max_scale": 4},
    {"free_space_integration_level": -1}, {"scale_ratios": (3.0, 1.5, 6.0)},
    {"voxel_size": 1e-5, "map_size": 100.0},
])
def test_map_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        MapConfig(**kwargs)


@pytest.mark.parametrize("kwargs", [
    {"sigma_model": "cubic"}, {"k_sigma": 0.0}, {"sigma_min": 0.1, "sigma_max": 0.01},
    {"tau_min": 0.5}, {"log_odds_min": 1.0}, {"weight_max": 0}, {"weight_max": 300},
])
def test_sensor_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        SensorConfig(**kwargs)


def test_config_yaml_round_trip():
    c = MapConfig(voxel_size=0.02, map_size=6.0, origin=(-3, -3, -1), sensor=sensor_preset("tum"),
                  free_space_integration_level=0)
    assert from_dict(MapConfig, to_dict(c)) == c
