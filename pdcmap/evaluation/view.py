"""Live or replayed 3D view of a mapping run through rerun (optional extra ``view``).

:func:`view_sequence` maps a sequence with one fusion strategy and logs, per frame on the
``frame`` timeline: the camera pose and frustum, the RGB image, raw and completed depth,
the network sigma, the fused depth actually integrated, and -- every ``map_every``
frames -- the map's occupied voxels (boxes at their true cell size) and a free-space
cross-section at a fixed height, so the map can be watched as it grows. ``save=PATH``
writes an ``.rrd`` recording without opening a viewer (``rerun PATH`` replays it).
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any, Callable

import numpy as np
from matplotlib import colormaps
from tqdm import tqdm

from pdcmap.completion.sources import CachedCompletion, CompletionSource
from pdcmap.data.frame import Sequence
from pdcmap.errors import ConfigError
from pdcmap.evaluation.frame_fusion import check_frame_pose, fused_inputs, integrate_fused, range_floor_source
from pdcmap.evaluation.fusion import FusionConfig, check_strategy, map_config_for_fusion
from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping.cross_section import cross_section

#: The most occupied cells logged per map snapshot (the finest first are dropped first).
MAX_BOXES = 200_000


def import_rerun() -> ModuleType:
    """Import ``rerun`` or raise a :class:`ConfigError` saying how to install it."""
    try:  # imported here: rerun is the optional extra ``view``
        import rerun as rr
    except ImportError:
        raise ConfigError("the 3D view needs rerun, which is not installed: "
                          "pip install 'pdcmap[view]' (or pip install rerun-sdk)") from None
    return rr


def _colourise(image: np.ndarray, vmax: float | None = None, cmap: str = "viridis") -> np.ndarray:
    """A float image as RGB uint8 through a matplotlib colour map (invalid = black)."""
    image = np.asarray(image, dtype=np.float32)
    valid = np.isfinite(image) & (image > 0)
    if vmax is None:
        vmax = float(np.percentile(image[valid], 99)) if valid.any() else 1.0
    scaled = np.clip(np.where(valid, image, 0) / max(vmax, 1e-9), 0, 1)
    rgb = (colormaps[cmap](scaled)[..., :3] * 255).astype(np.uint8)
    rgb[~valid] = 0
    return rgb


def _jpeg(rr: ModuleType, rgb: np.ndarray) -> Any:
    """An RGB panel as a JPEG-compressed rerun image (recordings stay small)."""
    image = rr.Image(np.ascontiguousarray(rgb, dtype=np.uint8))
    return image.compress(jpeg_quality=90) if hasattr(image, "compress") else image


def _set_frame(rec: Any, index: int) -> None:
    if hasattr(rec, "set_time"):
        rec.set_time("frame", sequence=int(index))
    else:  # rerun < 0.23
        rec.set_time_sequence("frame", int(index))


def occupied_boxes(occupancy_map: OccupancyMap, max_boxes: int = MAX_BOXES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres (N, 3), half sizes (N, 3) (m) and log-odds (N,) of occupied leaves."""
    leaves = occupancy_map.leaves()
    o = np.asarray(leaves.log_odds, dtype=np.float32)
    occ = np.asarray(leaves.observed, dtype=bool) & (o > 0)
    centres = np.asarray(leaves.centres_m, dtype=np.float64)[occ]
    half = np.asarray(leaves.size_m, dtype=np.float64)[occ] / 2.0
    o = o[occ]
    if len(o) > max_boxes:
        keep = np.argsort(-o, kind="stable")[:max_boxes]
        centres, half, o = centres[keep], half[keep], o[keep]
    return centres, np.repeat(half[:, None], 3, axis=1), o


def view_sequence(sequence: Sequence, map_config: MapConfig, strategy: str = "RC",
                  completion: CompletionSource | None = None, fusion: FusionConfig | None = None,
                  save: str | Path | None = None, spawn: bool = False, map_every: int = 5,
                  section_axis: str = "z", section_value: float | None = None,
                  max_frames: int | None = None, progress: bool = True,
                  map_factory: Callable[[], OccupancyMap] | None = None) -> OccupancyMap:
    """Map ``sequence`` with ``strategy`` and log everything to rerun.

    Parameters
    ----------
    sequence : pdcmap.data.Sequence
    map_config : pdcmap.mapping.MapConfig
    strategy : str
        A fusion strategy name.
    completion : CompletionSource, optional
        Needed by ``C``, ``RC-quadratic`` and ``RC``; its output is logged too.
    save : str or Path, optional
        Write the recording to this ``.rrd`` file (no viewer needed).
    spawn : bool
        Open a rerun viewer and stream to it (when ``save`` is not given).
    map_every : int
        Log the map (occupied voxels, free-space slice) every this many frames and at
        the last frame.
    section_axis, section_value : str, float
        Plane of the free-space slice; value None = mean camera position on that axis.
    max_frames : int, optional
        Stop after this many frames.

    Returns
    -------
    OccupancyMap
        The final map.
    """
    rr = import_rerun()
    check_strategy(strategy)
    if map_every < 1:
        raise ConfigError(f"map_every must be >= 1, got {map_every}")
    fusion = fusion or FusionConfig()
    map_config = map_config_for_fusion(map_config, fusion)
    cache = CachedCompletion(completion) if completion is not None else None
    if cache is not None:
        cache.check(sequence)
    beyond_range = range_floor_source(fusion, [strategy], completion)
    n = len(sequence) if max_frames is None else min(len(sequence), int(max_frames))
    axis_index = {"x": 0, "y": 1, "z": 2}[section_axis]
    if section_value is None:
        poses = np.asarray(sequence.poses, dtype=np.float64)
        section_value = float(poses[:n, axis_index, 3].mean())

    rec = rr.RecordingStream(application_id="pdcmap", recording_id=None)
    if save is not None:
        save = Path(save)
        save.parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(save))
    elif spawn:
        rec.spawn()
    occupancy_map = OccupancyMap(map_config) if map_factory is None else map_factory()
    intr = sequence.intrinsics
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/camera/image", rr.Pinhole(focal_length=[intr.fx, intr.fy],
                                             principal_point=[intr.cx, intr.cy],
                                             resolution=[intr.width, intr.height],
                                             camera_xyz=rr.ViewCoordinates.RDF), static=True)
    bar = None
    if progress:
        bar = tqdm(total=n, unit="frame", desc=f"view {strategy}", dynamic_ncols=True)
    trajectory = []
    try:
        for i in range(n):
            frame = sequence[i]
            T = check_frame_pose(sequence, i, frame)
            fused = fused_inputs(strategy, frame, i, map_config.sensor, cache, fusion, sequence, beyond_range)
            integrate_fused(occupancy_map, fused, T, frame.intrinsics, fusion)
            _set_frame(rec, i)
            rec.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
            trajectory.append(T[:3, 3].copy())
            rec.log("world/trajectory", rr.LineStrips3D([np.asarray(trajectory)], colors=[[255, 200, 0]]))
            rec.log("world/camera/image/rgb", _jpeg(rr, frame.rgb))
            rec.log("world/camera/image/depth_raw",
                    rr.DepthImage(np.nan_to_num(frame.depth, nan=0.0).astype(np.float32), meter=1.0))
            rec.log("images/rgb", _jpeg(rr, frame.rgb))
            rec.log("images/depth_raw", _jpeg(rr, _colourise(frame.depth, vmax=8.0, cmap="turbo")))
            rec.log("images/depth_fused", _jpeg(rr, _colourise(fused.depth, vmax=8.0, cmap="turbo")))
            if cache is not None:
                depth_c, sigma_c = cache.complete(i, frame)
                rec.log("images/depth_completed", _jpeg(rr, _colourise(depth_c, vmax=8.0, cmap="turbo")))
                rec.log("images/sigma", _jpeg(rr, _colourise(sigma_c, vmax=0.5, cmap="magma")))
            if fused.free_only is not None:
                rec.log("images/free_only", rr.Image((fused.free_only * 255).astype(np.uint8)))
            if (i + 1) % map_every == 0 or i == n - 1:
                centres, half, o = occupied_boxes(occupancy_map)
                strength = np.clip(o / 20.0, 0, 1)
                colours = np.stack([200 + 55 * strength, 80 * (1 - strength), 60 * (1 - strength)], 1)
                rec.log("world/map/occupied", rr.Boxes3D(centers=centres, half_sizes=half,
                                                         colors=colours.astype(np.uint8)))
                rgb, extent = cross_section(occupancy_map, section_axis, section_value)
                rec.log("images/free_space_slice", rr.Image(np.asarray(rgb, dtype=np.uint8)))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if hasattr(rec, "flush"):
            rec.flush()
        if save is not None and hasattr(rec, "disconnect"):
            rec.disconnect()
    return occupancy_map
