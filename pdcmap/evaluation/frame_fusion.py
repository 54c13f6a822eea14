"""One frame into one map: the per-frame glue around the fusion strategies.

:func:`fused_inputs` turns a frame (and its completion) into the ``integrate`` inputs of
one *track* -- a fusion strategy of :mod:`pdcmap.evaluation.fusion`, or
:data:`GROUND_TRUTH` for the reference map built from ground-truth depth;
:func:`integrate_fused` integrates them, first carving the range floor where the sensor
has seen the near range empty (:func:`near_range_seen_free`) and stopping free-space-only
rays at the surfaces the map already holds; :func:`range_floor_source` loads the
classifier the floor needs; :func:`check_frame_pose` validates the frame's pose and
:func:`outside_map` tells whether the frame's measurements miss the map cube and
:func:`raw_depth_problem` whether it has too little raw depth for its completion to be
trusted.
The sequence mapper (:mod:`pdcmap.evaluation.runner`) and the rerun view
(:mod:`pdcmap.evaluation.view`) both map frame by frame through these.
"""

from __future__ import annotations

import numpy as np
from skimage.measure import block_reduce

from pdcmap.completion.sources import (BeyondRangeSource, CompletionSource, StoredBeyondRange, beyond_range_record,
                                      beyond_range_source)
from pdcmap.data.frame import Frame, Intrinsics, Sequence, validate_pose
from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.fusion import (FREE_ONLY_STRATEGIES, MIN_TRUSTED_VALID_SHARE, NEEDS_COMPLETION, FusedFrame,
                                      FusionConfig, apply_range_floor, fuse, fuse_raw, stop_at_surfaces,
                                      valid_depth_mask)
from pdcmap.mapping import MapConfig, OccupancyMap, SensorConfig
from pdcmap.mapping.camera import intrinsics_tuple

#: Track name of the reference map built from ground-truth depth.
GROUND_TRUTH = "GT"

#: A frame whose camera is inside the map cube still counts as outside the map when
#: fewer than this share of its measured points fall inside the cube.
MIN_SHARE_INSIDE = 0.1
# Every this many pixels (in both directions) are tested by outside_map.
_POINT_STRIDE = 8


def raw_depth_problem(depth: np.ndarray) -> str | None:
    """Why a frame's completion is not to be trusted, or None: it has no valid raw depth
    (then every strategy integrates it as ``R``, :func:`~pdcmap.evaluation.fusion.fuse`),
    or less than :data:`~pdcmap.evaluation.fusion.MIN_TRUSTED_VALID_SHARE` of its pixels
    hold one."""
    share = float(valid_depth_mask(depth).mean())
    if share == 0:
        return "has no valid raw depth; it is integrated as R (not at all), its completion skipped"
    if share < MIN_TRUSTED_VALID_SHARE:
        return (f"has valid raw depth in only {100 * share:.1f} % of its pixels (< "
                f"{100 * MIN_TRUSTED_VALID_SHARE:g} %): its completion has too little to go on to be trusted")
    return None


def describe_cube(map_config: MapConfig) -> str:
    """The map cube's extent in words, ``"[x0, y0, z0] .. [x1, y1, z1] m"``."""
    lo = map_config.origin_m
    hi = lo + map_config.cube_size
    return f"[{', '.join(f'{v:.2f}' for v in lo)}] .. [{', '.join(f'{v:.2f}' for v in hi)}] m"


def outside_map(map_config: MapConfig, depth: np.ndarray, T_WC: np.ndarray, intrinsics: Intrinsics) -> str | None:
    """Why a frame's measurements miss the map cube, or None when they do not.

    A frame is outside the map when its camera centre is outside the cube, or when
    fewer than :data:`MIN_SHARE_INSIDE` of its measured points (valid raw depth within
    the near and far planes, one pixel in 8 x 8) fall inside it: what the map cannot
    hold is lost, so a wrong pose or a misplaced cube would otherwise empty the map
    without a word.

    Parameters
    ----------
    map_config : MapConfig
    depth : ndarray, (H, W) float
        Raw depth (m).
    T_WC : ndarray, (4, 4)
        Validated camera-to-world pose.
    intrinsics : Intrinsics

    Returns
    -------
    str or None
        E.g. ``"the camera at (1000.30, 0.20, 1.20) m is outside the map cube"``.
    """
    T = np.asarray(T_WC, dtype=np.float64)
    c = T[:3, 3]
    if not map_config.contains(c)[0]:
        return f"the camera at ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m is outside the map cube"
    s = _POINT_STRIDE
    z = np.asarray(depth, dtype=np.float64)[::s, ::s]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z) & (z > map_config.near_plane) & (z <= map_config.far_plane)
    if not valid.any():
        return None
    v, u = np.nonzero(valid)
    z = z[v, u]
    fx, fy, cx, cy = intrinsics_tuple(intrinsics)
    p_C = np.stack([(u * s - cx) / fx * z, (v * s - cy) / fy * z, z], axis=1)
    share = float(map_config.contains(p_C @ T[:3, :3].T + c).mean())
    if share < MIN_SHARE_INSIDE:
        return f"{100 * (1 - share):.0f} % of its measured points fall outside the map cube"
    return None


def check_frame_pose(sequence: Sequence, index: int, frame: Frame) -> np.ndarray:
    """The frame's pose as a validated 4x4 float64, or a :class:`DataError`."""
    where = sequence.location
    if frame.T_WC is None:
        raise DataError(where, f"frame {index} has no pose (missing groundtruth / trajectory)")
    try:
        return validate_pose(frame.T_WC, where=f"frame {index}")
    except ValueError as exc:
        raise DataError(where, f"{exc}; the sequence needs a valid camera pose for every frame") from None


def range_floor_source(fusion: FusionConfig, tracks, completion: CompletionSource | None = None
                       ) -> BeyondRangeSource | StoredBeyondRange | None:
    """The beyond-range classifier that the range floor of ``fusion`` needs for maps of
    ``tracks`` (loaded from ``fusion.range_classifier``), or None when the floor is off or
    no track is ``C`` or ``RC``.

    A ``completion`` folder that holds this classifier's probabilities (``pdcmap
    complete`` writes them) serves them instead, so no network runs at map time; a
    completion by the classifier's own network computes them in the same pass.

    Raises
    ------
    CheckpointError
        A missing, truncated or foreign classifier file.
    """
    if not fusion.range_floor_enabled or not any(t in FREE_ONLY_STRATEGIES for t in tracks):
        return None
    offered = getattr(completion, "beyond_range_for", None)
    if offered is not None:
        source = offered(beyond_range_record(fusion.range_classifier))
        if source is not None:
            return source
    return beyond_range_source(fusion.range_classifier, fusion.range_classifier_checkpoint)


def fused_inputs(track: str, frame: Frame, index: int, sensor: SensorConfig | None,
                 completion: CompletionSource | None, fusion: FusionConfig,
                 sequence: Sequence | None = None, beyond_range: BeyondRangeSource | None = None) -> FusedFrame:
    """The ``integrate`` inputs of one frame for one track (a strategy or ``"GT"``).

    A frame without any valid raw depth is integrated as ``R`` by every strategy (not
    at all), and its completion is not asked for (see :mod:`pdcmap.evaluation.fusion`).

    Parameters
    ----------
    track : str
        A fusion strategy name or :data:`GROUND_TRUTH`.
    frame : Frame
        Frame ``index`` of ``sequence``.
    index : int
    sensor : SensorConfig
        The map's sensor model.
    completion : CompletionSource or None
        Needed by the strategies of :data:`~pdcmap.evaluation.fusion.NEEDS_COMPLETION`.
    fusion : FusionConfig
    sequence : Sequence, optional
        Named in errors.
    beyond_range : BeyondRangeSource, optional
        The beyond-range classifier, for the range floor of ``C`` and ``RC``
        (:func:`~pdcmap.evaluation.fusion.mark_range_floor`); None: no floor.
    """
    if track == GROUND_TRUTH:
        if frame.depth_gt is None:
            raise DataError(sequence.location if sequence is not None else None,
                            f"frame {index} has no ground-truth depth (depth_gt); the "
                            "reference map needs a synthetic sequence")
        return fuse_raw(frame.depth_gt, sensor=sensor, config=fusion)
    if track in NEEDS_COMPLETION:
        if not valid_depth_mask(frame.depth).any():  # nothing measured: integrated as R, nothing completed
            return fuse_raw(frame.depth, sensor=sensor, config=fusion)
        if completion is None:
            raise ConfigError(f"strategy {track} needs a completion (a model, a baseline or a "
                              "`pdcmap complete` folder)")
        depth_c, sigma_c = completion.complete(index, frame)
        p = None
        if beyond_range is not None and fusion.range_floor_enabled and track in FREE_ONLY_STRATEGIES:
            p = beyond_range.probability(index, frame)
        return fuse(track, frame.depth, depth_c, sigma_c, sensor=sensor, config=fusion, beyond_range=p)
    return fuse(track, frame.depth, sensor=sensor, config=fusion)


def near_range_seen_free(occupancy_map: OccupancyMap, T_WC: np.ndarray, intrinsics: Intrinsics,
                         mask: np.ndarray, near_range_m: float) -> np.ndarray:
    """Pixels of ``mask`` whose ray the sensor has already seen empty over the sensor's
    minimum range.

    A surface nearer than the minimum range reads as a hole and looks, to the
    beyond-range classifier, like the room behind it (a door frame at 0.4 m beside a
    corridor). If it is there, no earlier measurement can have passed through it, so a
    ray whose every voxel from the map's near plane to ``near_range_m`` (camera depth)
    holds free evidence *from sensor pixels* has no such surface. Free space carved by
    completed pixels does not count (it would let the completion vouch for itself): the
    bounded rule counts each voxel's free-only updates, and a voxel passes only where its
    free evidence is more than those updates alone can give
    (:meth:`~pdcmap.mapping.OccupancyMap.segments_sensor_free`).

    Returns
    -------
    ndarray, (H, W) bool
        False outside ``mask``. All False for a map without the free-only cap.
    """
    mask = np.asarray(mask, bool)
    out = np.zeros(mask.shape, bool)
    if occupancy_map.config.sensor.free_only_cap <= 0 or not mask.any():
        return out
    rows, cols = np.nonzero(mask)
    fx, fy, cx, cy = intrinsics_tuple(intrinsics)
    rays = np.stack([(cols - cx) / fx, (rows - cy) / fy, np.ones(rows.size)], axis=1) @ T_WC[:3, :3].T
    near = float(occupancy_map.config.near_plane)
    start = T_WC[:3, 3] + near * rays
    end = T_WC[:3, 3] + max(float(near_range_m), near) * rays
    out[rows, cols] = occupancy_map.segments_sensor_free(start, end)
    return out


def integrate_fused(occupancy_map: OccupancyMap, fused: FusedFrame, T_WC: np.ndarray,
                    intrinsics: Intrinsics, fusion: FusionConfig) -> dict:
    """Integrate one fused frame, first stopping free-space-only rays at known surfaces.

    Pixels marked for the range floor (:func:`~pdcmap.evaluation.fusion.mark_range_floor`)
    are carved to it first where the sensor has seen their near range empty
    (:func:`near_range_seen_free`); the stop at known surfaces then applies to them too.

    With ``fusion.stop_at_known_surfaces`` the free-space-only pixels are cast into the
    map being built (one ray per ``known_surface_stride``^2 pixels) and pulled in front
    of the first occupied voxel they meet (:func:`pdcmap.evaluation.fusion.stop_at_surfaces`).
    Returns the map's integration statistics.

    Raises
    ------
    ConfigError
        If the frame has free-space-only pixels and the map's free-only cap is not the
        one ``fusion.rule`` needs (build the map from
        :func:`~pdcmap.evaluation.fusion.map_config_for_fusion`).
    """
    cap = occupancy_map.config.sensor.free_only_cap
    has_free_only = fused.free_only is not None and bool(fused.free_only.any())
    if has_free_only and cap != fusion.map_free_only_cap:
        raise ConfigError(f"fusion rule {fusion.rule!r} needs a map with free_only_cap {fusion.map_free_only_cap}, "
                          f"this map has {cap} (build its config with map_config_for_fusion)")
    if fused.range_floor is not None:
        seen = near_range_seen_free(occupancy_map, T_WC, intrinsics, fused.range_floor, fusion.near_range_m)
        fused = apply_range_floor(fused, seen, occupancy_map.config.sensor)
    if fusion.stop_at_known_surfaces and has_free_only:
        s = int(fusion.known_surface_stride)
        h, w = fused.depth.shape
        # One ray per s x s block, cast if any pixel of the block is free-space-only and
        # as far as the block's deepest such pixel, so that no pixel goes unchecked.
        reach = block_reduce(np.where(fused.free_only, fused.depth, np.float32(0.0)), (s, s), np.max, cval=0)
        hits = occupancy_map.first_occupied_depth(T_WC, _strided_intrinsics(intrinsics, s), reach > 0,
                                                  reach, fusion.known_surface_log_odds)
        if s > 1:
            hits = np.repeat(np.repeat(hits, s, axis=0), s, axis=1)[:h, :w]
        fused = stop_at_surfaces(fused, hits, occupancy_map.config.sensor, occupancy_map.voxel_size)
    return occupancy_map.integrate(fused.depth, T_WC, intrinsics, sigma=fused.sigma, free_only=fused.free_only)


def _strided_intrinsics(intrinsics: Intrinsics, s: int) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of the image subsampled as ``image[::s, ::s]`` (pixel (i, j) there
    is pixel (s i, s j) of the full image)."""
    fx, fy, cx, cy = intrinsics_tuple(intrinsics)
    return fx / s, fy / s, cx / s, cy / s
