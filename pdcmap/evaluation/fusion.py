"""Fusion strategies: raw and completed depth -> the inputs of ``OccupancyMap.integrate``.

The paper compares five ways of feeding a frame and its completion to the mapper
(DESIGN.md §3.6). Each is a pure function of the raw depth, the completed depth, the
network's per-pixel sigma and the sensor model, returning the ``depth``, ``sigma`` and
``free_only`` arguments of :meth:`pdcmap.mapping.OccupancyMap.integrate`:

============== ============================ ======================================
name           depth                        sigma
============== ============================ ======================================
``R``          raw                          sensor model sigma(z) (quadratic)
``C``          completed everywhere         network sigma
``RC-quadratic`` raw, completed in holes    sensor model sigma(z) everywhere
``RC-maxdepth``  raw, holes = 8 m           sensor model; 8/3 m in holes (3 sigma = 8 m)
``RC`` (ours)  raw, completed in holes      sensor model on raw, network on completed
============== ============================ ======================================

In ``C`` and ``RC`` a completed pixel whose network sigma exceeds
``free_only_factor`` (2) times the sensor-model sigma at its completed depth is
integrated as free space only: the network is unsure *where* the surface is, but the
space in front of its estimate is still very likely empty.

One deliberate change from the paper: a free-space-only pixel carves free space only up
to ``free_only_margin_sigmas`` (default 1) sigma in front of its completed depth. The
network's errors are correlated from frame to frame (the same wall is guessed too far
in every view), so the map's accumulation treats one systematic overshoot as many
independent observations, and the paper's ramp (free updates right up to the estimate)
then carves free space through walls. On the demo hall (240 frames, 3 cm) the paper's
rule gives 87.3 m^3 correct / 23.0 m^3 incorrect free space, a 1 sigma margin
80.3 / 2.52, 2 sigma 61.4 / 0.04 (R alone: 49.4 / 0.04; the ``margin`` rule).
``rule="paper"`` restores the paper's rule.

How free-space-only evidence is fused is a rule chosen by name (``FusionConfig.rule``,
``--fusion-rule``; :data:`FUSION_RULES`):

- ``"paper"``: every view summed, no margin (the paper);
- ``"margin"``: every view summed, free space only up to ``free_only_margin_sigmas``
  (1) sigma in front of the completed depth;
- ``"bounded"`` (the default): the completion as one correlated source. The map counts, per voxel,
  the updates it took from free-space-only pixels and takes at most
  ``free_only_cap`` (K) of them (``SensorConfig.free_only_cap``, see
  :mod:`pdcmap.mapping.integrator`), so K views of the same overshoot count as K, not
  as every view; sensor pixels add up as always and override (a voxel the sensor sees
  occupied is no longer held free by completion evidence). The margin
  ``free_only_margin_sigmas`` applies as well (0 for none). The map must be built with
  the cap (:func:`map_config_for_fusion`); :func:`~pdcmap.evaluation.frame_fusion.integrate_fused`
  refuses a map whose cap does not match the rule.

Measured (3 cm, ``benchmarks/fusion_rules.py``; the README's "Why a margin is needed at
all"): without a margin no K beats the margin's trade-off (office 3000008 K = 8 gives
154.5 / 2.86 m^3 correct / incorrect free space against the margin's 155.6 / 0.53): the
map keeps a voxel's first K completion updates, often weak ones from views where it
lies just in front of the estimate. With the margin too (the default: K = 6, 1 sigma)
it finds what ``margin`` finds (at most 0.14 % less) with 2-30 % less false free space
on all sixteen README sequences (demo hall 80.16 / 2.29 against 80.30 / 2.52): where the
sensor later sees a voxel occupied, the completion's evidence there is dropped instead
of outvoting it. Its cost: a 4-bit count per cell in the maps of ``C`` and ``RC`` only
(:func:`map_config_for_fusion` gives the others none), 11-20 % more integration time per
frame and 8-22 % more live memory on the costliest sequences, once the blocks of free
space that the completion alone carved to its bound are pruned (see
:func:`pdcmap.mapping.integrator.finish_frame`).

A second safeguard, also on by default (``stop_at_known_surfaces``): a free-space-only
ray stops in front of the first surface the map already holds as occupied
(:func:`stop_at_surfaces`, using :meth:`pdcmap.mapping.OccupancyMap.first_occupied_depth`).
The map integrates by projecting voxels into the image, so without it a completion that
guesses a wall metres too far (a wall closer than the sensor's minimum range reads as
a hole, and the network fills it with the room behind) carves free space through the
wall into the next room.

A physical floor, also on by default with ``bounded`` (``range_floor``): a hole pixel
whose surface lies beyond the sensor's range is empty at least up to that range, while
the 1 sigma margin stops well short of the network's far walls. So a free-space-only hole
pixel that the beyond-range classifier (:mod:`pdcmap.completion.beyond_range`) calls far
(p > 0.99) carves at least to 0.95 x the frame's furthest measurement
(:func:`mark_range_floor`), but only where the sensor has already seen the ray's first
``near_range_m`` (the sensor's minimum range) empty
(:func:`~pdcmap.evaluation.frame_fusion.near_range_seen_free`): a surface nearer than the
minimum range reads as a hole and looks like the room behind it, and the classifier
cannot tell it; no earlier measurement can have passed through such a surface. The
bounded rule is what makes the sensor's evidence visible: the map counts each voxel's
free-only updates (c <= ``free_only_cap``), and c of them alone never take it below
c x ``log_odds_min`` (:meth:`pdcmap.mapping.OccupancyMap.segments_sensor_free`).

A frame without any valid raw depth (a covered lens, a sensor dropout: all zero or NaN)
is integrated as ``R`` by every strategy, that is not at all: with no measurement, a
completion (or the max-depth fill) would create free space and surfaces from nothing,
and a user expects a frame that measured nothing to add nothing. A frame with some
valid depth but less than :data:`MIN_TRUSTED_VALID_SHARE` (5 %) of its pixels is fused
as usual, but the completion has too little to go on to be trusted, and the sequence
mapper warns about it (:func:`pdcmap.evaluation.frame_fusion.raw_depth_problem`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pdcmap.errors import ConfigError, DataError
from pdcmap.mapping.config import MapConfig, SensorConfig
from pdcmap.mapping.sensor_model import sigma_from_depth

#: Strategy names in the order the paper's tables list them.
STRATEGIES: tuple[str, ...] = ("R", "C", "RC-quadratic", "RC-maxdepth", "RC")
#: The strategies that feed free-space-only pixels (the only maps a free-only cap acts on).
FREE_ONLY_STRATEGIES: tuple[str, ...] = ("C", "RC")

#: Rules for fusing free-space-only (completed) evidence (see the module docstring).
FUSION_RULES: tuple[str, ...] = ("paper", "margin", "bounded")

#: Strategies that need a completion (depth + sigma) of every frame.
NEEDS_COMPLETION: frozenset[str] = frozenset({"C", "RC-quadratic", "RC"})

#: Below this share of pixels with valid raw depth a frame's completion (or fill) is not
#: trusted: such frames are warned about; frames with no valid depth integrate as ``R``.
MIN_TRUSTED_VALID_SHARE = 0.05

#: Human-readable labels (the paper's names) for tables and plots.
LABELS: dict[str, str] = {
    "R": "R (raw)",
    "C": "C (completed)",
    "RC-quadratic": "R+C, quadratic unc.",
    "RC-maxdepth": "R+C, max depth",
    "RC": "R+C (ours)",
}


@dataclass
class FusionConfig:
    """Parameters of the fusion strategies (paper defaults).

    Attributes
    ----------
    free_only_factor : float
        In ``C`` and ``RC``, a completed pixel whose network sigma exceeds this factor
        times the sensor-model sigma at its completed depth is integrated as free space
        only. ``inf`` (or any value <= 0, meaning "off") disables the rule.
    max_depth_fill_m : float
        ``RC-maxdepth``: depth (m) given to pixels without raw depth.
    max_depth_three_sigma_m : float
        ``RC-maxdepth``: 3 sigma (m) of the filled pixels (paper: 8 m, so sigma = 8/3 m).
    rule : str
        How free-space-only evidence is fused: ``"paper"``, ``"margin"`` or ``"bounded"``
        (default; see the module docstring). ``"paper"`` ignores
        ``free_only_margin_sigmas`` (it has none).
    free_only_cap : int
        ``"bounded"``: how many free-space-only updates a voxel takes at most (1..14,
        default 6; the other rules ignore it).
    free_only_margin_sigmas : float
        Default 1 (see the module docstring for why). 0 (the paper): a free-space-only pixel is integrated with its completed depth
        and network sigma, so space up to 3 sigma in front of the estimate gets full
        free updates and the band within 3 sigma of it weaker ones. k > 0: free space
        only up to k sigma in front of the estimate -- the pixel is integrated with
        depth ``z - k sigma`` and the sensor model's (small) sigma there -- so that
        completions that overshoot a surface by less than k sigma carve nothing
        behind it, even when many frames repeat the same overshoot.
    stop_at_known_surfaces : bool
        Free-space-only pixels carve only up to the first voxel the map already holds
        with o > ``known_surface_log_odds`` along their ray (see :func:`stop_at_surfaces`).
        Not in the paper; ``False`` restores its behaviour.
    known_surface_log_odds : float
        Log-odds above which a mapped voxel stops a free-space-only ray (0: more likely
        occupied than free).
    known_surface_stride : int
        Cast one ray per ``stride x stride`` pixels (the nearest ray serves its
        neighbours), to keep the cost per frame small.
    range_floor : bool
        The physical floor (``"bounded"`` only; see :func:`mark_range_floor`): a
        free-space-only hole pixel that the beyond-range classifier calls far carves at
        least to ``range_floor_fraction`` x the frame's furthest measurement, where the
        map has already seen its first ``near_range_m`` empty. Not in the paper.
    range_floor_probability : float
        The classifier's probability above which a pixel counts as beyond range.
    range_floor_fraction : float
        The floor, as a fraction of the frame's furthest valid measurement (the
        sensor's range, or a range cut's), left short of it for the sensor model's ramp.
    near_range_m : float
        The sensor's minimum range (m): surfaces nearer than this read as holes, so a
        ray is carved to the floor only where its first ``near_range_m`` are known empty
        (0.8 m: the synthetic sensor's; a Kinect's is about 0.5 m).
    range_classifier : str
        The beyond-range classifier file (``"default"``: the shipped model's).
    range_classifier_checkpoint : str
        The model it was trained on ("" = the shipped model).
    """

    free_only_factor: float = 2.0
    rule: str = "bounded"
    free_only_cap: int = 6
    max_depth_fill_m: float = 8.0
    max_depth_three_sigma_m: float = 8.0
    free_only_margin_sigmas: float = 1.0
    stop_at_known_surfaces: bool = True
    known_surface_log_odds: float = 0.0
    known_surface_stride: int = 2
    range_floor: bool = True
    range_floor_probability: float = 0.99
    range_floor_fraction: float = 0.95
    near_range_m: float = 0.8
    range_classifier: str = "default"
    range_classifier_checkpoint: str = ""

    def __post_init__(self) -> None:
        if not np.isfinite(self.max_depth_fill_m) or self.max_depth_fill_m <= 0:
            raise ConfigError(f"max_depth_fill_m must be positive, got {self.max_depth_fill_m}")
        if not np.isfinite(self.max_depth_three_sigma_m) or self.max_depth_three_sigma_m <= 0:
            raise ConfigError(
                f"max_depth_three_sigma_m must be positive, got {self.max_depth_three_sigma_m}"
            )
        if np.isnan(self.free_only_factor):
            raise ConfigError("free_only_factor must not be NaN")
        if self.rule not in FUSION_RULES:
            raise ConfigError(f"unknown fusion rule {self.rule!r}; choose from {', '.join(FUSION_RULES)}")
        if int(self.free_only_cap) != self.free_only_cap or not 1 <= self.free_only_cap <= 14:
            raise ConfigError(f"free_only_cap must be an integer in 1..14, got {self.free_only_cap}")
        if not np.isfinite(self.free_only_margin_sigmas) or self.free_only_margin_sigmas < 0:
            raise ConfigError(f"free_only_margin_sigmas must be >= 0, got {self.free_only_margin_sigmas}")
        if not np.isfinite(self.known_surface_log_odds):
            raise ConfigError(f"known_surface_log_odds must be finite, got {self.known_surface_log_odds}")
        if int(self.known_surface_stride) != self.known_surface_stride or self.known_surface_stride < 1:
            raise ConfigError(f"known_surface_stride must be an integer >= 1, got {self.known_surface_stride}")
        if not 0 < self.range_floor_probability < 1:
            raise ConfigError(f"range_floor_probability must lie in (0, 1), got {self.range_floor_probability}")
        if not 0 < self.range_floor_fraction <= 1:
            raise ConfigError(f"range_floor_fraction must lie in (0, 1], got {self.range_floor_fraction}")
        if not (np.isfinite(self.near_range_m) and self.near_range_m > 0):
            raise ConfigError(f"near_range_m must be positive, got {self.near_range_m}")

    @property
    def free_only_enabled(self) -> bool:
        """Whether the "network sigma too large -> free space only" rule is on."""
        return bool(np.isfinite(self.free_only_factor) and self.free_only_factor > 0)

    @property
    def margin_sigmas(self) -> float:
        """The free-only margin the rule applies (sigmas; 0 for ``"paper"``)."""
        return 0.0 if self.rule == "paper" else float(self.free_only_margin_sigmas)

    @property
    def range_floor_enabled(self) -> bool:
        """Whether the range floor applies: asked for, and the ``"bounded"`` rule, whose
        bound on completion evidence is what tells the sensor's free space apart."""
        return bool(self.range_floor) and self.rule == "bounded"

    @property
    def map_free_only_cap(self) -> int:
        """The ``SensorConfig.free_only_cap`` the rule needs in the map (0: none)."""
        return int(self.free_only_cap) if self.rule == "bounded" else 0


def map_config_for_fusion(map_config: MapConfig, config: FusionConfig, strategy: str | None = None) -> MapConfig:
    """``map_config`` with the free-only cap that fusion rule ``config.rule`` needs.

    With ``strategy`` one that feeds no free-space-only pixels (``R``, ``RC-quadratic``,
    ``RC-maxdepth``, the reference ``"GT"``), the cap is 0: such maps are the same with
    or without it, and without it their cells' counts are never written (the count
    array's pages stay uncommitted).
    """
    cap = config.map_free_only_cap if strategy is None or strategy in FREE_ONLY_STRATEGIES else 0
    if map_config.sensor.free_only_cap == cap:
        return map_config
    return replace(map_config, sensor=replace(map_config.sensor, free_only_cap=cap))


@dataclass
class FusedFrame:
    """The arguments of ``OccupancyMap.integrate`` for one frame.

    Attributes
    ----------
    depth : ndarray, (H, W) float32
        Depth to integrate, metres; 0 = no measurement (never carves free space).
    sigma : ndarray, (H, W) float32, or None
        Per-pixel depth uncertainty (m); 0 where ``depth`` is 0. None means "the
        map's own sensor model", which is what ``R`` and ``RC-quadratic`` use.
    free_only : ndarray, (H, W) bool, or None
        Pixels to integrate as free space only; None = none.
    range_floor : ndarray, (H, W) bool, or None
        Free-space-only pixels that may be carved to ``range_floor_m``
        (:func:`mark_range_floor`) where the map knows their near range is empty
        (:func:`apply_range_floor`); None = none.
    range_floor_m : float
        The floor (m, camera depth).
    """

    depth: np.ndarray
    sigma: np.ndarray | None
    free_only: np.ndarray | None
    range_floor: np.ndarray | None = None
    range_floor_m: float = 0.0

    def integrate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments ``depth``, ``sigma``, ``free_only`` for ``integrate``."""
        return {"depth": self.depth, "sigma": self.sigma, "free_only": self.free_only}


def check_strategy(name: str) -> str:
    """Return ``name`` if it is a known strategy, else raise :class:`ConfigError`."""
    if name not in STRATEGIES:
        raise ConfigError(f"unknown fusion strategy {name!r}; choose from {', '.join(STRATEGIES)}")
    return name


def parse_strategies(text: str | list[str] | tuple[str, ...]) -> list[str]:
    """Parse a comma-separated list of strategy names (``"R,RC"``), keeping order.

    Raises
    ------
    ConfigError
        On an unknown name, a duplicate, or an empty list.
    """
    names = [s.strip() for s in text.split(",")] if isinstance(text, str) else [str(s) for s in text]
    names = [n for n in names if n]
    if not names:
        raise ConfigError("no fusion strategy given")
    for n in names:
        check_strategy(n)
    if len(set(names)) != len(names):
        raise ConfigError(f"strategy listed twice in {names}")
    return names


def valid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """Pixels holding a measurement: finite and > 0."""
    depth = np.asarray(depth)
    return np.isfinite(depth) & (depth > 0)


def model_sigma(depth: np.ndarray, sensor: SensorConfig) -> np.ndarray:
    """The sensor model's depth uncertainty sigma(z) (m) of DESIGN §3.1.

    Uses :func:`pdcmap.mapping.sensor_model.sigma_from_depth`, so the strategies use
    exactly the sigma the map computes itself (quadratic in both paper presets).

    Parameters
    ----------
    depth : ndarray, (H, W)
        Depth in metres; invalid pixels get sigma 0.
    sensor : pdcmap.mapping.SensorConfig
        The map's sensor model (quadratic or linear sigma, k_sigma, clamps).
    """
    depth = np.asarray(depth, dtype=np.float32)
    valid = valid_depth_mask(depth)
    out = np.zeros(depth.shape, dtype=np.float32)
    if valid.any():
        out[valid] = np.asarray(sigma_from_depth(depth[valid], sensor), dtype=np.float32)
    return out


def _check_image(name: str, image: np.ndarray | None, shape: tuple[int, ...] | None) -> np.ndarray:
    if image is None:
        raise DataError(None, f"{name} is required by this strategy but was not given")
    image = np.asarray(image)
    if image.ndim != 2:
        raise DataError(None, f"{name} must be a 2-D image, got shape {image.shape}")
    if shape is not None and image.shape != shape:
        raise DataError(
            None,
            f"{name} is {image.shape[1]}x{image.shape[0]} but the raw depth is "
            f"{shape[1]}x{shape[0]} (mismatched resolutions)",
        )
    return image.astype(np.float32, copy=False)


def _clean_depth(depth: np.ndarray) -> np.ndarray:
    """Depth as float32 with every invalid pixel (NaN, inf, <= 0) set to 0."""
    depth = np.asarray(depth, dtype=np.float32)
    return np.where(valid_depth_mask(depth), depth, np.float32(0.0)).astype(np.float32)


def _completed(
    completed_depth: np.ndarray | None, network_sigma: np.ndarray | None, shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated completed depth and sigma, and the mask of usable completed pixels.

    A completed pixel is usable when its depth is valid and its sigma finite and > 0.
    """
    cd = _clean_depth(_check_image("completed depth", completed_depth, shape))
    cs = _check_image("network sigma", network_sigma, shape)
    ok = valid_depth_mask(cd) & np.isfinite(cs) & (cs > 0)
    return cd, np.where(ok, cs, np.float32(0.0)).astype(np.float32), ok


def _free_only_rule(
    completed_depth: np.ndarray, network_sigma: np.ndarray, candidates: np.ndarray,
    sensor: SensorConfig, config: FusionConfig,
) -> np.ndarray | None:
    """Completed pixels (among ``candidates``) whose sigma > factor x sigma_model(z)."""
    if not config.free_only_enabled:
        return None
    quad = model_sigma(completed_depth, sensor)
    return candidates & (network_sigma > np.float32(config.free_only_factor) * quad)


def _pull_free_only(fused: FusedFrame, mask: np.ndarray, depth_new: np.ndarray, sensor: SensorConfig) -> FusedFrame:
    """Free-space-only pixels ``mask`` moved to ``depth_new`` (m; <= 0 drops the pixel)
    with the sensor model's sigma there: free space up to the new depth, no band behind."""
    depth_new = np.maximum(np.asarray(depth_new, np.float32), np.float32(0.0))
    depth = fused.depth.copy()
    sigma = fused.sigma.copy() if fused.sigma is not None else model_sigma(fused.depth, sensor)
    depth[mask] = depth_new
    sigma[mask] = model_sigma(depth_new, sensor)  # 0 where the pixel is dropped
    return replace(fused, depth=depth, sigma=sigma, free_only=fused.free_only & (depth > 0))


def _apply_free_only_margin(fused: FusedFrame, sensor: SensorConfig, config: FusionConfig) -> FusedFrame:
    """Pull free-space-only pixels ``k`` sigma towards the camera (see FusionConfig)."""
    k = config.margin_sigmas
    if k <= 0 or fused.free_only is None or fused.sigma is None or not fused.free_only.any():
        return fused
    m = fused.free_only
    return _pull_free_only(fused, m, fused.depth[m] - np.float32(k) * fused.sigma[m], sensor)


def mark_range_floor(fused: FusedFrame, raw_depth: np.ndarray, beyond_range: np.ndarray | None,
                     config: FusionConfig) -> FusedFrame:
    """Mark the free-space-only hole pixels that may be carved to the range floor.

    A hole pixel whose surface lies beyond the sensor's range is empty at least up to
    that range, whatever its completed depth; the 1 sigma margin in front of a far
    completion stops well short of it (README: "Where the free space RC leaves lies").
    So a free-space-only hole pixel that the beyond-range classifier
    (:mod:`pdcmap.completion.beyond_range`) calls far, with probability above
    ``config.range_floor_probability``, is marked to carve at least to the floor:
    ``config.range_floor_fraction`` x the frame's furthest valid measurement (the
    range of the sensor, or of a range cut; a frame that sees nothing far has a lower
    floor, which is only safer). Whether it is carved is decided against the map
    (:func:`apply_range_floor`): the classifier cannot tell a surface nearer than the
    sensor's minimum range, which reads as a hole too.

    Parameters
    ----------
    fused : FusedFrame
        A strategy's output (``C`` or ``RC``).
    raw_depth : ndarray, (H, W)
        The frame's raw depth (m).
    beyond_range : ndarray, (H, W) float, or None
        The classifier's probability; None marks nothing.
    config : FusionConfig

    Returns
    -------
    FusedFrame
        ``fused`` with ``range_floor`` and ``range_floor_m`` set (unchanged when the floor
        is off, there is no probability or no pixel qualifies).
    """
    if not config.range_floor_enabled or beyond_range is None or fused.free_only is None:
        return fused
    raw = _clean_depth(_check_image("raw depth", raw_depth, None))
    p = _check_image("beyond-range probability", beyond_range, raw.shape)
    valid = raw > 0
    mask = fused.free_only & ~valid & (p > np.float32(config.range_floor_probability))
    if not valid.any() or not mask.any():
        return fused
    return replace(fused, range_floor=mask, range_floor_m=float(config.range_floor_fraction * raw.max()))


def apply_range_floor(fused: FusedFrame, near_range_free: np.ndarray, sensor: SensorConfig) -> FusedFrame:
    """Carve the marked pixels (:func:`mark_range_floor`) whose near range the map knows
    to be empty at least to ``fused.range_floor_m``.

    Parameters
    ----------
    fused : FusedFrame
    near_range_free : ndarray, (H, W) bool
        Pixels whose ray the map already holds empty over the sensor's minimum range
        (:func:`pdcmap.evaluation.frame_fusion.near_range_seen_free`).
    sensor : pdcmap.mapping.SensorConfig

    Returns
    -------
    FusedFrame
        Those pixels integrated as free space up to ``max(depth, range_floor_m)`` with
        the sensor model's sigma there (as the margin integrates them); nothing marked
        any more.
    """
    if fused.range_floor is None:
        return fused
    floor = np.float32(fused.range_floor_m)
    m = fused.range_floor & np.asarray(near_range_free, bool) & (fused.depth < floor)
    out = replace(fused, range_floor=None)
    if not m.any():
        return out
    return _pull_free_only(out, m, np.full(int(m.sum()), floor, np.float32), sensor)


def stop_at_surfaces(fused: FusedFrame, surface_depth: np.ndarray, sensor: SensorConfig,
                     voxel_size: float) -> FusedFrame:
    """Keep free-space-only pixels from carving through known surfaces.

    Parameters
    ----------
    fused : FusedFrame
    surface_depth : ndarray, (H, W)
        Camera depth (m) of the first occupied voxel along each pixel's ray in the map
        being built (inf where none; see ``OccupancyMap.first_occupied_depth``).
    sensor : pdcmap.mapping.SensorConfig
    voxel_size : float
        The map's finest voxel edge (m).

    Returns
    -------
    FusedFrame
        Free-space-only pixels whose depth reaches a surface are pulled in front of it,
        to ``z_s - voxel_size - 3 sigma(z_s)``, so that not even the ramp of the inverse
        sensor model touches the surface's voxels, and get the sensor-model sigma there;
        pixels left with no depth are dropped. Other pixels are unchanged.
    """
    if fused.free_only is None or not fused.free_only.any():
        return fused
    surface_depth = np.asarray(surface_depth, dtype=np.float32)
    if surface_depth.shape != fused.depth.shape:
        raise DataError(None, f"surface depth has shape {surface_depth.shape}, the frame {fused.depth.shape}")
    hit = fused.free_only & np.isfinite(surface_depth)
    if not hit.any():
        return fused
    zs = surface_depth[hit]
    limit = zs - np.float32(voxel_size) - np.float32(3.0) * np.asarray(sigma_from_depth(zs, sensor), np.float32)
    m = hit.copy()
    m[hit] = fused.depth[hit] > limit
    if not m.any():
        return fused
    return _pull_free_only(fused, m, limit[m[hit]], sensor)


def fuse_raw(raw_depth: np.ndarray, sensor: SensorConfig | None = None, config: FusionConfig | None = None,
             **_: Any) -> FusedFrame:
    """``R``: raw depth with the sensor model's sigma (left to the map: ``sigma=None``)."""
    return FusedFrame(depth=_clean_depth(_check_image("raw depth", raw_depth, None)), sigma=None,
                      free_only=None)


def fuse_completed(raw_depth: np.ndarray, completed_depth: np.ndarray, network_sigma: np.ndarray,
                   sensor: SensorConfig, config: FusionConfig | None = None) -> FusedFrame:
    """``C``: the completed depth everywhere with the network sigma.

    Pixels whose network sigma exceeds ``config.free_only_factor`` x sigma_model at the
    completed depth are free space only. Pixels the network left without depth (or with
    a non-positive sigma) are not integrated.
    """
    config = config or FusionConfig()
    shape = np.shape(raw_depth)
    cd, cs, ok = _completed(completed_depth, network_sigma, shape)
    depth = np.where(ok, cd, np.float32(0.0)).astype(np.float32)
    fused = FusedFrame(depth=depth, sigma=cs, free_only=_free_only_rule(cd, cs, ok, sensor, config))
    return _apply_free_only_margin(fused, sensor, config)


def fuse_raw_completed_quadratic(raw_depth: np.ndarray, completed_depth: np.ndarray,
                                 network_sigma: np.ndarray | None = None, sensor: SensorConfig | None = None,
                                 config: FusionConfig | None = None) -> FusedFrame:
    """``RC-quadratic``: raw depth where valid, completed depth in the holes, and the
    sensor model's sigma everywhere (the network sigma is ignored)."""
    raw = _clean_depth(_check_image("raw depth", raw_depth, None))
    cd = _clean_depth(_check_image("completed depth", completed_depth, raw.shape))
    raw_ok = raw > 0
    depth = np.where(raw_ok, raw, cd).astype(np.float32)
    return FusedFrame(depth=depth, sigma=None, free_only=None)


def fuse_raw_max_depth(raw_depth: np.ndarray, sensor: SensorConfig, config: FusionConfig | None = None,
                       **_: Any) -> FusedFrame:
    """``RC-maxdepth``: raw depth where valid; every invalid pixel filled with the
    maximum range (8 m) and sigma = max_depth_three_sigma_m / 3 (8/3 m)."""
    config = config or FusionConfig()
    raw = _clean_depth(_check_image("raw depth", raw_depth, None))
    raw_ok = raw > 0
    depth = np.where(raw_ok, raw, np.float32(config.max_depth_fill_m)).astype(np.float32)
    sigma = np.where(raw_ok, model_sigma(raw, sensor),
                     np.float32(config.max_depth_three_sigma_m / 3.0)).astype(np.float32)
    return FusedFrame(depth=depth, sigma=sigma, free_only=None)


def fuse_raw_completed(raw_depth: np.ndarray, completed_depth: np.ndarray,
                       network_sigma: np.ndarray, sensor: SensorConfig,
                       config: FusionConfig | None = None) -> FusedFrame:
    """``RC`` (ours): raw depth with the sensor-model sigma where valid; completed depth
    with the network sigma where the raw depth is invalid; uncertain completed pixels
    (sigma > factor x sigma_model at the completed depth) as free space only."""
    config = config or FusionConfig()
    raw = _clean_depth(_check_image("raw depth", raw_depth, None))
    cd, cs, ok = _completed(completed_depth, network_sigma, raw.shape)
    raw_ok = raw > 0
    fill = ~raw_ok & ok
    depth = np.where(raw_ok, raw, np.where(fill, cd, np.float32(0.0))).astype(np.float32)
    sigma = np.where(raw_ok, model_sigma(raw, sensor), np.where(fill, cs, np.float32(0.0)))
    fused = FusedFrame(depth=depth, sigma=sigma.astype(np.float32),
                       free_only=_free_only_rule(cd, cs, fill, sensor, config))
    return _apply_free_only_margin(fused, sensor, config)


_FUSERS = {
    "R": fuse_raw,
    "C": fuse_completed,
    "RC-quadratic": fuse_raw_completed_quadratic,
    "RC-maxdepth": fuse_raw_max_depth,
    "RC": fuse_raw_completed,
}


def fuse(strategy: str, raw_depth: np.ndarray, completed_depth: np.ndarray | None = None,
         network_sigma: np.ndarray | None = None, sensor: SensorConfig | None = None,
         config: FusionConfig | None = None, beyond_range: np.ndarray | None = None) -> FusedFrame:
    """Apply fusion strategy ``strategy`` to one frame.

    Parameters
    ----------
    strategy : str
        One of :data:`STRATEGIES`.
    raw_depth : ndarray, (H, W)
        Raw sensor depth (m); 0 or NaN = no measurement.
    completed_depth, network_sigma : ndarray, (H, W), optional
        The completion network's depth and sigma (m); required by ``C``,
        ``RC-quadratic`` (depth only) and ``RC``.
    sensor : pdcmap.mapping.SensorConfig
        The map's sensor model (for sigma(z) in the fill and free-only rules).
    config : FusionConfig, optional
    beyond_range : ndarray, (H, W), optional
        The beyond-range classifier's probability: ``C`` and ``RC`` mark the pixels of
        the range floor (:func:`mark_range_floor`).

    Returns
    -------
    FusedFrame
        ``depth``, ``sigma`` and ``free_only`` for ``OccupancyMap.integrate`` (and the
        range floor's marks). A frame without any valid raw depth gives ``R``'s (no
        update) whatever the strategy: nothing measured, nothing invented.
    """
    fuser = _FUSERS[check_strategy(strategy)]
    config = config or FusionConfig()
    if strategy != "R" and not valid_depth_mask(raw_depth).any():
        return fuse_raw(raw_depth, sensor=sensor, config=config)
    if strategy in ("R", "RC-maxdepth"):
        return fuser(raw_depth, sensor=sensor, config=config)
    fused = fuser(raw_depth, completed_depth, network_sigma, sensor, config)
    if strategy in FREE_ONLY_STRATEGIES:
        fused = mark_range_floor(fused, raw_depth, beyond_range, config)
    return fused
