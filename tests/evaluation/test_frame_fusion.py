"""One frame into one map (pdcmap.evaluation.frame_fusion): free-space-only rays stop at
the surfaces the map already holds."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.errors import ConfigError
from pdcmap.evaluation.fusion import FusionConfig, fuse
from pdcmap.mapping.config import interiornet

SENSOR = interiornet()  # sigma(z) = clamp(0.0016 z^2, 0.005, 0.02)


def quad(z):
    return np.clip(0.0016 * np.float64(z) ** 2, 0.005, 0.02)


def test_free_only_rays_stop_at_walls_the_map_already_holds():
    """A wall seen by raw depth, then a completion that guesses it 4 m too far (a wall
    closer than the sensor's minimum range is a hole): with the default fusion nothing
    behind the wall turns free; with the surface check off the rays carve through it."""
    from pdcmap.data.frame import Intrinsics
    from pdcmap.evaluation.frame_fusion import integrate_fused
    from pdcmap.evaluation.fusion import map_config_for_fusion
    from pdcmap.mapping import OccupancyMap
    from pdcmap.mapping.config import MapConfig

    intr = Intrinsics(fx=20.0, fy=20.0, cx=7.5, cy=5.5, width=16, height=12)
    wall = np.full((12, 16), 2.0, np.float32)
    no_raw = np.zeros((12, 16), np.float32)
    no_raw[0, 0] = 2.0  # one pixel of the wall (a frame with no raw depth at all is not completed)
    completed = np.full((12, 16), 6.0, np.float32)
    sigma = np.full((12, 16), 0.8, np.float32)
    behind_wall = np.array([[0.0, 0.0, 2.6], [0.0, 0.0, 3.5]])
    free = np.log(0.0004 / 0.9996)

    def map_with(config):
        m = OccupancyMap(map_config_for_fusion(MapConfig(voxel_size=0.05, map_size=12.8, origin=(-6.4, -6.4, -1.0),
                                                         sensor=SENSOR), config))
        for _ in range(3):
            integrate_fused(m, fuse("R", wall, sensor=SENSOR, config=config), np.eye(4), intr, config)
        for _ in range(20):
            f = fuse("RC", no_raw, completed, sigma, sensor=SENSOR, config=config)
            integrate_fused(m, f, np.eye(4), intr, config)
        return m

    stopped = map_with(FusionConfig())
    carved = map_with(FusionConfig(stop_at_known_surfaces=False))
    assert (carved.log_odds(behind_wall) < free).all()
    assert not (stopped.log_odds(behind_wall) < free).any()
    assert stopped.log_odds(np.array([[0.0, 0.0, 1.0]]))[0] < free  # in front: still free
    assert stopped.log_odds(np.array([[0.0, 0.0, 2.0]]))[0] > 0  # the wall stays occupied
    with pytest.raises(ConfigError):
        FusionConfig(known_surface_stride=0)


def test_surface_stop_checks_every_free_only_pixel_with_a_strided_cast():
    """With one ray per 2 x 2 block, free-space-only pixels off the ray grid (odd rows and
    columns here) are still stopped by the wall."""
    from pdcmap.data.frame import Intrinsics
    from pdcmap.evaluation.fusion import FusedFrame, map_config_for_fusion
    from pdcmap.evaluation.frame_fusion import integrate_fused
    from pdcmap.mapping import OccupancyMap
    from pdcmap.mapping.config import MapConfig

    intr = Intrinsics(fx=20.0, fy=20.0, cx=7.5, cy=5.5, width=16, height=12)
    config = FusionConfig(known_surface_stride=2)
    m = OccupancyMap(map_config_for_fusion(MapConfig(voxel_size=0.05, map_size=12.8, origin=(-6.4, -6.4, -1.0),
                                                     sensor=SENSOR), config))
    for _ in range(3):
        integrate_fused(m, fuse("R", np.full((12, 16), 2.0, np.float32), sensor=SENSOR), np.eye(4), intr, config)
    free_only = np.zeros((12, 16), bool)
    free_only[1::2, 1::2] = True
    depth = np.where(free_only, np.float32(5.0), np.float32(0.0)).astype(np.float32)
    sigma = np.where(free_only, quad(np.float32(5.0)), np.float32(0.0)).astype(np.float32)
    for _ in range(20):
        integrate_fused(m, FusedFrame(depth, sigma, free_only), np.eye(4), intr, config)
    free = np.log(0.0004 / 0.9996)
    assert not (m.log_odds(np.array([[0.0, 0.0, 2.6], [0.0, 0.0, 3.5]])) < free).any()
