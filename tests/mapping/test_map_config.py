"""Building a map configuration from a preset and placing its cube on a scene."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.errors import ConfigError
from pdcmap.mapping.config import MapConfig, map_config_from_preset, scene_centre


def test_map_config_from_preset():
    cfg = map_config_from_preset("tum", voxel_size=0.05, map_size=6.4, origin=(1, 2, 3))
    assert cfg.sensor.k_sigma == pytest.approx(0.0025) and cfg.voxel_size == 0.05
    assert cfg.origin == (1.0, 2.0, 3.0)
    assert map_config_from_preset().origin is None
    with pytest.raises(ConfigError, match="unknown sensor preset"):
        map_config_from_preset("kinect")
    with pytest.raises(ConfigError, match="map configuration: voxel_size"):
        map_config_from_preset(voxel_size=-1.0)


def test_scene_centre_and_centred_cube():
    positions = np.array([[0.0, 0.0, 1.0], [2.0, 2.0, 1.0], [np.nan, 0.0, 0.0]])
    np.testing.assert_allclose(scene_centre(positions), [1.0, 1.0, 1.0])
    bounds = (np.zeros(3), np.array([12.0, 8.0, 4.0]))
    np.testing.assert_allclose(scene_centre(positions, bounds), [6.0, 4.0, 2.0])
    assert scene_centre(np.full((2, 3), np.nan)) is None
    cfg = MapConfig(voxel_size=0.05, map_size=6.4).centred_on(np.array([1.01, 1.0, 1.0]))
    assert np.allclose(np.asarray(cfg.origin) / 0.05, np.round(np.asarray(cfg.origin) / 0.05))
    np.testing.assert_allclose(np.asarray(cfg.origin) + cfg.cube_size / 2, [1.0, 1.0, 1.0], atol=0.025)
    assert map_config_from_preset(voxel_size=0.05, map_size=6.4, centre=np.array([1.01, 1.0, 1.0])) == cfg
    assert scene_centre(None) is None


def test_scene_centre_ignores_outlier_cameras():
    # Two poses 1e6 m off (a corrupt groundtruth line) must not move the cube off the scene.
    rng = np.random.default_rng(0)
    positions = rng.uniform(-1.0, 1.0, (50, 3)) + [2.0, 3.0, 1.5]
    positions[[7, 30], 0] += 1e6
    np.testing.assert_allclose(scene_centre(positions), np.median(positions, axis=0))
    assert np.all(np.abs(scene_centre(positions) - [2.0, 3.0, 1.5]) < 0.5)


def test_map_config_contains():
    cfg = MapConfig(voxel_size=0.1, map_size=1.6, origin=(1.0, 0.0, 0.0))
    points = np.array([[1.0, 0.0, 0.0], [2.59, 1.59, 1.59], [2.6, 0.5, 0.5], [0.99, 0.5, 0.5], [np.nan, 1, 1]])
    assert cfg.contains(points).tolist() == [True, True, False, False, False]
