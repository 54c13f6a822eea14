"""The map configuration for mapping a given sequence.

:func:`build_map_config` reads what it needs from the sequence (the scene bounds of a
synthetic layout, else the camera positions) and hands plain arrays to
:func:`pdcmap.mapping.config.scene_centre` and
:func:`~pdcmap.mapping.config.map_config_from_preset`, which know nothing of sequences.
"""

from __future__ import annotations

import numpy as np

from pdcmap.data.frame import Sequence
from pdcmap.errors import DataError
from pdcmap.mapping.config import MapConfig, map_config_from_preset, scene_centre


def scene_bounds_of(sequence: Sequence) -> tuple[np.ndarray, np.ndarray] | None:
    """Bounding box (m) of a synthetic sequence's scene, from ``meta.yaml``'s
    ``scene.bounds`` (the rooms; ``scene.ply`` may also hold a far backdrop), or None."""
    try:
        lo, hi = sequence.meta["scene"]["bounds"]
        lo, hi = np.asarray(lo, dtype=np.float64).reshape(3), np.asarray(hi, dtype=np.float64).reshape(3)
    except (TypeError, KeyError, ValueError):
        return None
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        return None
    return lo, hi


def camera_positions(sequence: Sequence) -> np.ndarray:
    """(N, 3) float64 camera centres (m) of the sequence's poses; one row at the world
    origin for a sequence without poses."""
    poses = np.asarray(sequence.poses, dtype=np.float64)
    return poses[:, :3, 3] if poses.size else np.zeros((1, 3))


def build_map_config(sequence: Sequence, preset: str = "interiornet", voxel_size: float | None = None,
                     map_size: float | None = None, origin: tuple[float, float, float] | None = None,
                     **overrides) -> MapConfig:
    """The :class:`MapConfig` for mapping ``sequence`` with a sensor preset.

    Parameters
    ----------
    sequence : pdcmap.data.Sequence
    preset : {"interiornet", "tum"}
        The paper's sensor model for synthetic or TUM data.
    voxel_size, map_size : float, optional
        Metres; default the map's defaults (0.0146 m, 15 m cube).
    origin : (3,) float, optional
        World min corner of the cube; default centred on the scene: the middle of
        :func:`scene_bounds_of` when known (a synthetic scene), else the median camera
        position (robust to a few wrong poses), rounded to whole voxels.
    **overrides
        Other :class:`MapConfig` fields.

    Raises
    ------
    ConfigError
        Unknown preset or invalid map settings.
    DataError
        The cube is to be centred on the cameras but no frame has a valid pose.
    """
    centre = None
    if origin is None:  # the scene's bounds when known, else its cameras (read only then)
        bounds = scene_bounds_of(sequence)
        centre = scene_centre(camera_positions(sequence) if bounds is None else None, bounds)
    config = map_config_from_preset(preset, voxel_size=voxel_size, map_size=map_size, origin=origin,
                                    centre=centre, **overrides)
    if origin is None and centre is None:
        raise DataError(sequence.location, "no frame has a valid pose")
    return config
