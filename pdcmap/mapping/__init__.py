"""Multi-resolution probabilistic occupancy mapping (DESIGN.md §3).

``OccupancyMap(MapConfig(...))`` integrates depth frames with MultiresOFusion
semantics and answers point, region and volume queries. The parts are kept apart as in
supereight: :mod:`~pdcmap.mapping.sensor_model` (sigma, tau, inverse sensor model),
:mod:`~pdcmap.mapping.camera` (intrinsics and pose as the kernels take them),
:mod:`~pdcmap.mapping.pyramid` (min/max depth pooling), :mod:`~pdcmap.mapping.octree`
(storage, scales, propagation), :mod:`~pdcmap.mapping.integrator` (classification and
updates), :mod:`~pdcmap.mapping.queries`, :mod:`~pdcmap.mapping.io` (the map file
format); :mod:`~pdcmap.mapping.reference` is a dense reference integrator for tests.
This package takes plain arrays and does not import :mod:`pdcmap.data`.
"""

from pdcmap.mapping.config import PRESETS, MapConfig, SensorConfig, interiornet, sensor_preset, tum
from pdcmap.mapping.occupancy_map import Leaves, OccupancyMap

presets = PRESETS

__all__ = [
    "Leaves",
    "MapConfig",
    "OccupancyMap",
    "PRESETS",
    "SensorConfig",
    "interiornet",
    "presets",
    "sensor_preset",
    "tum",
]
