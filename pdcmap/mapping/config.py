"""Configuration of the occupancy map and its sensor model (DESIGN.md §3.1-3.4).

Two dataclasses, loadable from YAML with :func:`pdcmap.config.from_dict`:

- :class:`SensorConfig`: depth uncertainty sigma(z), surface thickness tau(z), the
  log-odds clamps and the weight cap. Presets :func:`interiornet` and :func:`tum` hold
  the paper's values.
- :class:`MapConfig`: voxel size, size and placement of the map cube, near/far planes,
  the coarse free-space option and the block scale thresholds.

:func:`map_config_from_preset` builds the map configuration a command asks for (a
sensor preset, voxel and cube size, the cube placed by its origin or centred on a
scene: :func:`scene_centre` of the camera positions or scene bounds,
:meth:`MapConfig.centred_on`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from pdcmap.errors import ConfigError

#: Names accepted by :attr:`SensorConfig.sigma_model`.
SIGMA_MODELS = ("quadratic", "linear")

# A requested cube may come out up to this fraction smaller than asked when rounding
# to a power of two voxels, so that the paper's "15 m at 0.0146 m" is 1024 voxels
# (14.95 m) rather than 2048.
_CUBE_TOLERANCE = 0.01


@dataclass(frozen=True)
class SensorConfig:
    """Per-pixel measurement model and inverse sensor model parameters.

    Parameters
    ----------
    sigma_model : {"quadratic", "linear"}
        sigma(z) = clamp(k_sigma z^2, ...) or clamp(k_sigma z, ...).
    k_sigma : float
        Coefficient of the sigma model (1/m for quadratic, unitless for linear).
    sigma_min, sigma_max : float
        Clamp of sigma(z) in metres.
    k_tau : float
        Surface thickness coefficient: tau(z) = clamp(k_tau z, tau_min, tau_max).
    tau_min, tau_max : float
        Clamp of tau(z) in metres.
    log_odds_min, log_odds_max : float
        Clamp of one update l (l_min is reached 3 sigma in front of the surface).
    weight_max : int
        Cap of the per-cell observation count w (1..255).
    free_only_cap : int
        Updates from free-space-only pixels a cell accepts (0..14; 0, the default:
        no bound, today's maps bit for bit). A caller marks pixels free space only
        when their depth is not a measurement (a completion's): their errors repeat
        from view to view, so K views of the same overshoot must not count as more
        than K. With K > 0 each cell (and each node value of free space integrated at
        coarse levels) counts the free-only updates it took and ignores any past K;
        sensor pixels update it as always, and the first occupied update (l > 0)
        from a sensor pixel to a cell holding free-only evidence restarts the cell
        from that update and closes it to free-only pixels for good (the sensor
        overrides). Costs half a byte per cell (4 bits; see :mod:`pdcmap.mapping.octree`).
    """

    sigma_model: str = "quadratic"
    k_sigma: float = 0.0016
    sigma_min: float = 0.005
    sigma_max: float = 0.02
    k_tau: float = 0.026
    tau_min: float = 0.06
    tau_max: float = 0.16
    log_odds_min: float = -5.015
    log_odds_max: float = 5.015
    weight_max: int = 20
    free_only_cap: int = 0

    def __post_init__(self) -> None:
        if self.sigma_model not in SIGMA_MODELS:
            raise ValueError(f"sigma_model must be one of {SIGMA_MODELS}, got {self.sigma_model!r}")
        for name in ("k_sigma", "sigma_min", "sigma_max", "k_tau", "tau_min", "tau_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        if self.sigma_min > self.sigma_max:
            raise ValueError(f"sigma_min {self.sigma_min} > sigma_max {self.sigma_max}")
        if self.tau_min > self.tau_max:
            raise ValueError(f"tau_min {self.tau_min} > tau_max {self.tau_max}")
        if not (self.log_odds_min < 0 < self.log_odds_max):
            raise ValueError(
                f"need log_odds_min < 0 < log_odds_max, got {self.log_odds_min}, {self.log_odds_max}"
            )
        if not (isinstance(self.weight_max, (int, np.integer)) and 1 <= self.weight_max <= 255):
            raise ValueError(f"weight_max must be an integer in 1..255, got {self.weight_max!r}")
        if not (isinstance(self.free_only_cap, (int, np.integer)) and 0 <= self.free_only_cap <= 14):
            raise ValueError(f"free_only_cap must be an integer in 0..14, got {self.free_only_cap!r}")

    @property
    def sigma_model_id(self) -> int:
        """0 for quadratic, 1 for linear (what the compiled kernels take)."""
        return SIGMA_MODELS.index(self.sigma_model)


def interiornet() -> SensorConfig:
    """The paper's sensor model for the InteriorNet (synthetic) experiments."""
    return SensorConfig(sigma_model="quadratic", k_sigma=0.0016, sigma_min=0.005, sigma_max=0.02,
                        k_tau=0.026, tau_min=0.06, tau_max=0.16)


def tum() -> SensorConfig:
    """The paper's sensor model for the TUM RGB-D experiments."""
    return SensorConfig(sigma_model="quadratic", k_sigma=0.0025, sigma_min=0.0098, sigma_max=0.0294,
                        k_tau=0.05, tau_min=0.06, tau_max=0.16)


#: Sensor presets by name.
PRESETS = {"interiornet": interiornet, "tum": tum}


def sensor_preset(name: str) -> SensorConfig:
    """The :class:`SensorConfig` preset called ``name`` (``"interiornet"`` or ``"tum"``)."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown sensor preset {name!r}; known: {sorted(PRESETS)}") from None


def cube_voxels(map_size: float, voxel_size: float) -> int:
    """Edge of the map cube in voxels: ``map_size / voxel_size`` rounded up to 2^k.

    The cube may be up to 1 % smaller than ``map_size`` (15 m at 0.0146 m gives 1024
    voxels = 14.95 m, the paper's map). At least 16 voxels (one node above the blocks).
    """
    n = map_size / voxel_size * (1.0 - _CUBE_TOLERANCE)
    k = max(4, int(math.ceil(math.log2(max(n, 1.0)))))
    return 1 << k


@dataclass(frozen=True)
class MapConfig:
    """Configuration of an :class:`~pdcmap.mapping.OccupancyMap`.

    Parameters
    ----------
    voxel_size : float
        Edge of a finest voxel in metres.
    map_size : float
        Requested edge of the map cube in metres; rounded up to 2^k voxels
        (see :func:`cube_voxels`).
    origin : tuple of 3 floats or None
        World coordinates (m) of the cube's minimum corner; None centres the cube on
        the world origin.
    sensor : SensorConfig
        The measurement and inverse sensor model.
    free_space_integration_level : int
        Coarse free-space integration. 0: free space is integrated voxel by voxel in
        blocks (finest, slowest). n >= 1: octants entirely in front of the surface are
        integrated in bulk when their edge is at least 8 * 2^(n-1) voxels (1, the
        default: blocks and every node above them).
    near_plane, far_plane : float
        Valid depth range in metres: pixels outside it are invalid (no update), and
        points closer to the camera plane than ``near_plane`` are not updated.
    saturated_free_log_odds : float
        A region whose maximum o is at or below this is "saturated free" and pruned.
    scale_ratios : tuple of 3 floats
        Block scale thresholds on ratio = (z_block / f_x) / voxel_size: scale 0 below
        the first, 1 below the second, 2 below the third, else 3.
    scale_hysteresis : float
        Depth margin (m) a block must pass a threshold by before its scale changes.
    max_scale : int
        Coarsest block scale allowed (0..3); 0 keeps every block at full resolution.
    """

    voxel_size: float = 0.0146
    map_size: float = 15.0
    origin: tuple[float, float, float] | None = None
    sensor: SensorConfig = field(default_factory=SensorConfig)
    free_space_integration_level: int = 1
    near_plane: float = 0.1
    far_plane: float = 20.0
    saturated_free_log_odds: float = -95.0
    scale_ratios: tuple[float, float, float] = (1.5, 3.0, 6.0)
    scale_hysteresis: float = 0.25
    max_scale: int = 3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.voxel_size) and self.voxel_size > 0):
            raise ValueError(f"voxel_size must be finite and > 0, got {self.voxel_size}")
        if not (math.isfinite(self.map_size) and self.map_size > 0):
            raise ValueError(f"map_size must be finite and > 0, got {self.map_size}")
        if cube_voxels(self.map_size, self.voxel_size) > (1 << 16):
            raise ValueError(
                f"map of {self.map_size} m at {self.voxel_size} m needs more than 65536 voxels per edge"
            )
        if self.origin is not None:
            origin = tuple(float(v) for v in self.origin)
            if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
                raise ValueError(f"origin must be 3 finite numbers, got {self.origin!r}")
            object.__setattr__(self, "origin", origin)
        if not isinstance(self.sensor, SensorConfig):
            raise ValueError(f"sensor must be a SensorConfig, got {type(self.sensor).__name__}")
        if not (isinstance(self.free_space_integration_level, (int, np.integer))
                and self.free_space_integration_level >= 0):
            raise ValueError(
                f"free_space_integration_level must be an integer >= 0, got {self.free_space_integration_level!r}"
            )
        if not (0 < self.near_plane < self.far_plane):
            raise ValueError(f"need 0 < near_plane < far_plane, got {self.near_plane}, {self.far_plane}")
        if not self.saturated_free_log_odds < 0:
            raise ValueError(f"saturated_free_log_odds must be < 0, got {self.saturated_free_log_odds}")
        ratios = tuple(float(r) for r in self.scale_ratios)
        if len(ratios) != 3 or not (0 < ratios[0] < ratios[1] < ratios[2]):
            raise ValueError(f"scale_ratios must be 3 increasing positive numbers, got {self.scale_ratios!r}")
        object.__setattr__(self, "scale_ratios", ratios)
        if not self.scale_hysteresis >= 0:
            raise ValueError(f"scale_hysteresis must be >= 0, got {self.scale_hysteresis}")
        if self.max_scale not in (0, 1, 2, 3):
            raise ValueError(f"max_scale must be 0..3, got {self.max_scale!r}")

    @property
    def size_voxels(self) -> int:
        """Edge of the map cube in finest voxels (a power of two)."""
        return cube_voxels(self.map_size, self.voxel_size)

    @property
    def levels(self) -> int:
        """k with size_voxels = 2^k (the root's level)."""
        return self.size_voxels.bit_length() - 1

    @property
    def cube_size(self) -> float:
        """Edge of the map cube in metres."""
        return self.size_voxels * self.voxel_size

    @property
    def origin_m(self) -> np.ndarray:
        """World coordinates (m) of the cube's minimum corner, (3,) float64."""
        if self.origin is None:
            return np.full(3, -0.5 * self.cube_size)
        return np.asarray(self.origin, dtype=np.float64)

    @property
    def bulk_free_min_level(self) -> int:
        """Finest octree level (log2 of edge in voxels) integrated as free in bulk.

        Levels are 3 (blocks) .. :attr:`levels`; a value above :attr:`levels` means
        bulk free-space integration is off.
        """
        if self.free_space_integration_level == 0:
            return 1 << 30
        return 2 + int(self.free_space_integration_level)

    def with_(self, **changes) -> "MapConfig":
        """A copy with some fields changed (``dataclasses.replace``)."""
        return replace(self, **changes)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each world point ``(N, 3)`` (m) lies inside the map cube
        ``[origin, origin + cube_size)``; False for non-finite points. ``(N,)`` bool."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        lo = self.origin_m
        with np.errstate(invalid="ignore"):
            return np.all((p >= lo) & (p < lo + self.cube_size), axis=1)

    def centred_on(self, centre: np.ndarray) -> "MapConfig":
        """A copy whose cube is centred on ``centre`` ((3,) m, world).

        The origin is rounded to whole voxels, so that maps made with the same settings
        share their grid exactly.
        """
        centre = np.asarray(centre, dtype=np.float64)
        origin = np.round((centre - 0.5 * self.cube_size) / self.voxel_size) * self.voxel_size
        return self.with_(origin=tuple(float(v) for v in origin))


def scene_centre(camera_positions: np.ndarray | None,
                 scene_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray | None:
    """Centre of a scene in world coordinates ((3,) float64, m).

    Parameters
    ----------
    camera_positions : (N, 3) array or None
        Camera centres (m); rows with NaN or infinite values are ignored. Their
        per-axis median is the centre: unlike the mean, a few wrong poses (one
        1e6 m off) do not move it. Not used (and may be None) when ``scene_bounds``
        are given.
    scene_bounds : ((3,), (3,)) arrays, optional
        Min and max corner of the scene (m); when given, its middle is the centre.

    Returns
    -------
    ndarray or None
        None when there are no bounds and no finite camera position.
    """
    if scene_bounds is not None:
        return 0.5 * (np.asarray(scene_bounds[0], np.float64) + np.asarray(scene_bounds[1], np.float64))
    if camera_positions is None:
        return None
    t = np.asarray(camera_positions, dtype=np.float64).reshape(-1, 3)
    t = t[np.all(np.isfinite(t), axis=1)]
    return np.median(t, axis=0) if len(t) else None


def map_config_from_preset(preset: str = "interiornet", voxel_size: float | None = None,
                           map_size: float | None = None, origin: tuple[float, float, float] | None = None,
                           centre: np.ndarray | None = None, **overrides) -> MapConfig:
    """The :class:`MapConfig` of a sensor preset with the given grid.

    Parameters
    ----------
    preset : {"interiornet", "tum"}
        The paper's sensor model for synthetic or TUM data (:data:`PRESETS`).
    voxel_size, map_size : float, optional
        Metres; default the map's defaults (0.0146 m, 15 m cube).
    origin : (3,) float, optional
        World min corner of the cube (m).
    centre : (3,) float, optional
        Without ``origin``: centre the cube on this point (m, see
        :meth:`MapConfig.centred_on`). With neither, the origin stays None (the cube
        centred on the world origin).
    **overrides
        Other :class:`MapConfig` fields.

    Raises
    ------
    ConfigError
        Unknown preset or invalid map settings.
    """
    try:
        sensor = sensor_preset(preset)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    kwargs = dict(overrides)
    if voxel_size is not None:
        kwargs["voxel_size"] = float(voxel_size)
    if map_size is not None:
        kwargs["map_size"] = float(map_size)
    try:
        config = MapConfig(sensor=sensor, **kwargs)
    except ValueError as exc:
        raise ConfigError(f"map configuration: {exc}") from None
    if origin is not None:
        return config.with_(origin=tuple(float(v) for v in origin))
    return config.centred_on(centre) if centre is not None else config
