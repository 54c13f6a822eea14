"""The map configuration for a sequence (pdcmap.evaluation.map_setup)."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.errors import ConfigError

from _eval_scene import room_sequence


@pytest.fixture(scope="module")
def room():
    return room_sequence(8)


def test_build_map_config_centres_the_cube_on_the_scene(room):
    from pdcmap.data.frame import FirstFrames
    from pdcmap.evaluation.map_setup import build_map_config

    cfg = build_map_config(room, preset="tum", voxel_size=0.05, map_size=6.4)
    assert cfg.sensor.k_sigma == pytest.approx(0.0025)  # the TUM preset
    centre = np.asarray(cfg.origin) + cfg.cube_size / 2
    np.testing.assert_allclose(centre, np.median(room.poses[:, :3, 3], axis=0), atol=0.05)  # robust to outliers
    assert np.allclose(np.asarray(cfg.origin) / 0.05, np.round(np.asarray(cfg.origin) / 0.05))

    # A synthetic layout's meta.yaml bounds (the rooms) win over the camera positions.
    class WithMeta(FirstFrames):
        meta = {"scene": {"bounds": [[0.0, 0.0, 0.0], [12.0, 8.0, 4.0]]}}

    cfg = build_map_config(WithMeta(room, len(room)), voxel_size=0.05, map_size=15.0)
    np.testing.assert_allclose(np.asarray(cfg.origin) + cfg.cube_size / 2, [6.0, 4.0, 2.0], atol=0.05)
    with pytest.raises(ConfigError, match="preset"):
        build_map_config(room, preset="kinect")
