"""Map a sequence with one or several fusion strategies: resumable, with progress.

:class:`SequenceMapper` integrates every frame of a sequence into one occupancy map per
*track* (a fusion strategy, or ``"GT"`` for the ground-truth reference map), shares one
completion per frame between the tracks, saves all maps every N frames, and continues an
interrupted run from its last save (``resume=True``) to the same final maps as an
uninterrupted run.

Checkpoints live in ``OUT/checkpoint/``: one map file per track, named by the next
frame to integrate, and ``state.json`` (written last, atomically) pointing at them. A
kill at any moment leaves ``state.json`` naming a complete, consistent set of files.

Completions come from a :class:`CompletionSource`: a folder written by
``pdcmap complete`` (:class:`CompletedFolder`), a network pipeline
(:class:`PipelineCompletion`) or a classical baseline (:class:`BaselineCompletion`).
"""

from __future__ import annotations

import csv
import io
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
from skimage.measure import block_reduce

from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.fusion import (
    NEEDS_COMPLETION,
    FusedFrame,
    FusionConfig,
    check_strategy,
    fuse,
    fuse_raw,
    stop_at_surfaces,
)
from pdcmap.io_utils import atomic_write_text

#: Track name of the reference map built from ground-truth depth.
GROUND_TRUTH = "GT"

STATE_FILE = "state.json"
CHECKPOINT_DIR = "checkpoint"
STATE_VERSION = 1


# --------------------------------------------------------------------------- completion


class CompletionSource:
    """Completed depth and network sigma for the frames of one sequence.

    Subclasses implement :meth:`complete`; :meth:`check` validates the source against
    the sequence before any work starts.
    """

    #: Short description stored in checkpoints (a resumed run must use the same source).
    description: str = "completion"

    def check(self, sequence: Any) -> None:  # pragma: no cover - trivial default
        """Raise :class:`DataError` if the source cannot serve ``sequence``."""

    def complete(self, index: int, frame: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(depth (H, W) float32 m, sigma (H, W) float32 m)`` for frame ``index``."""
        raise NotImplementedError


def _sequence_path(sequence: Any) -> Path | str | None:
    for attr in ("path", "root", "folder"):
        p = getattr(sequence, attr, None)
        if p is not None:
            return p
    return getattr(sequence, "name", None)


def _check_completion_shape(where: Any, depth: np.ndarray, sigma: np.ndarray,
                            raw_shape: tuple[int, int], index: int) -> None:
    if depth.shape != tuple(raw_shape) or sigma.shape != tuple(raw_shape):
        raise DataError(
            where,
            f"frame {index}: completed depth is {depth.shape[1]}x{depth.shape[0]} "
            f"(sigma {sigma.shape[1]}x{sigma.shape[0]}) but the raw depth is "
            f"{raw_shape[1]}x{raw_shape[0]} (mismatched resolutions)",
        )


class CompletedFolder(CompletionSource):
    """Completions written by ``pdcmap complete`` (see :mod:`pdcmap.completion.completed_io`).

    Parameters
    ----------
    path : str or Path
        The completion folder (``completion.yaml``, ``depth_completed.txt``,
        ``sigma.txt`` and the PNGs).

    Raises
    ------
    DataError
        If the folder is not a finished completion.
    """

    def __init__(self, path: str | Path):
        from pdcmap.completion.completed_io import read_completion

        self.path = Path(path)
        self._completed = read_completion(self.path)
        self.description = f"folder:{self.path.resolve()}"

    def __len__(self) -> int:
        return len(self._completed)

    def check(self, sequence: Any) -> None:
        """Same frame count, timestamps and resolution as ``sequence``, else DataError."""
        n, m = len(sequence), len(self._completed)
        if m < n:
            raise DataError(self.path, f"holds {m} completed frames but the sequence has {n}; "
                                       "run `pdcmap complete` on the whole sequence")
        h, w = sequence.intrinsics.height, sequence.intrinsics.width
        ch, cw = self._completed.intrinsics.height, self._completed.intrinsics.width
        if (ch, cw) != (h, w):
            raise DataError(self.path, f"completed depth is {cw}x{ch} but the raw depth is {w}x{h} "
                                       "(mismatched resolutions)")
        self._completed.check_matches(sequence)

    def complete(self, index: int, frame: Any) -> tuple[np.ndarray, np.ndarray]:
        depth, sigma = self._completed.load_completion(index)
        depth = np.asarray(depth, dtype=np.float32)
        sigma = np.asarray(sigma, dtype=np.float32)
        _check_completion_shape(self.path, depth, sigma, frame.depth.shape, index)
        return depth, sigma


class PipelineCompletion(CompletionSource):
    """Completes each frame on the fly with a :class:`CompletionPipeline`.

    Parameters
    ----------
    pipeline : CompletionPipeline
        Anything with ``complete(rgb, depth) -> (depth, sigma)``.
    description : str
        Identifies the model in checkpoints (e.g. the checkpoint path).
    """

    def __init__(self, pipeline: Any, description: str = "pipeline"):
        self.pipeline = pipeline
        self.description = description

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None) -> "PipelineCompletion":
        """Load a model (None = the shipped default model)."""
        from pdcmap.completion.pipeline import CompletionPipeline

        return cls(CompletionPipeline.from_checkpoint(path),
                   description=f"model:{Path(path).resolve() if path else 'default'}")

    def complete(self, index: int, frame: Any) -> tuple[np.ndarray, np.ndarray]:
        depth, sigma = self.pipeline.complete(frame.rgb, frame.depth)
        depth, sigma = np.asarray(depth, dtype=np.float32), np.asarray(sigma, dtype=np.float32)
        _check_completion_shape(self.description, depth, sigma, frame.depth.shape, index)
        return depth, sigma


class BaselineCompletion(CompletionSource):
    """Completes each frame with a classical method (``ipbasic`` or ``telea``) of
    :mod:`pdcmap.completion.baselines`, with its heuristic uncertainty as sigma."""

    def __init__(self, method: str = "ipbasic"):
        from pdcmap.completion.methods import NETWORK, load_method

        if method.strip().lower() == NETWORK:
            raise ConfigError("the network is not a baseline; give a checkpoint instead")
        self.method = method
        self.description = f"baseline:{method}"
        self._baseline = load_method(method)

    def complete(self, index: int, frame: Any) -> tuple[np.ndarray, np.ndarray]:
        depth, sigma = self._baseline.complete(frame.rgb, frame.depth)
        return np.asarray(depth, dtype=np.float32), np.asarray(sigma, dtype=np.float32)


class CachedCompletion(CompletionSource):
    """Wraps a source so several tracks of one frame share a single completion."""

    def __init__(self, source: CompletionSource):
        self.source = source
        self.description = source.description
        self._key: int | None = None
        self._value: tuple[np.ndarray, np.ndarray] | None = None

    def check(self, sequence: Any) -> None:
        self.source.check(sequence)

    def complete(self, index: int, frame: Any) -> tuple[np.ndarray, np.ndarray]:
        if self._key != index:
            self._value = self.source.complete(index, frame)
            self._key = index
        assert self._value is not None
        return self._value


# --------------------------------------------------------------------------- frames


def check_frame_pose(sequence: Any, index: int, frame: Any) -> np.ndarray:
    """The frame's pose as a validated 4x4 float64, or a :class:`DataError`."""
    from pdcmap.data.frame import validate_pose

    T = getattr(frame, "T_WC", None)
    where = _sequence_path(sequence)
    if T is None:
        raise DataError(where, f"frame {index} has no pose (missing groundtruth / trajectory)")
    try:
        return validate_pose(T, where=f"frame {index}")
    except ValueError as exc:
        raise DataError(where, f"{exc}; the sequence needs a valid camera pose for every frame") from None


def fused_inputs(track: str, frame: Any, index: int, sensor: Any,
                 completion: CompletionSource | None, fusion: FusionConfig,
                 sequence: Any = None) -> FusedFrame:
    """The ``integrate`` inputs of one frame for one track (a strategy or ``"GT"``)."""
    if track == GROUND_TRUTH:
        if frame.depth_gt is None:
            raise DataError(_sequence_path(sequence),
                            f"frame {index} has no ground-truth depth (depth_gt); the "
                            "reference map needs a synthetic sequence")
        return fuse_raw(frame.depth_gt, sensor=sensor, config=fusion)
    if track in NEEDS_COMPLETION:
        if completion is None:
            raise ConfigError(f"strategy {track} needs a completion (a model, a baseline or a "
                              "`pdcmap complete` folder)")
        depth_c, sigma_c = completion.complete(index, frame)
        return fuse(track, frame.depth, depth_c, sigma_c, sensor=sensor, config=fusion)
    return fuse(track, frame.depth, sensor=sensor, config=fusion)


def integrate_fused(occupancy_map: Any, fused: FusedFrame, T_WC: np.ndarray, intrinsics: Any,
                    fusion: FusionConfig) -> dict:
    """Integrate one fused frame, first stopping free-space-only rays at known surfaces.

    With ``fusion.stop_at_known_surfaces`` the free-space-only pixels are cast into the
    map being built (one ray per ``known_surface_stride``^2 pixels) and pulled in front
    of the first occupied voxel they meet (:func:`pdcmap.evaluation.fusion.stop_at_surfaces`).
    Returns the map's integration statistics.
    """
    if fusion.stop_at_known_surfaces and fused.free_only is not None and fused.free_only.any():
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


def _strided_intrinsics(intrinsics: Any, s: int) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of the image subsampled as ``image[::s, ::s]`` (pixel (i, j) there
    is pixel (s i, s j) of the full image)."""
    from pdcmap.mapping.integrator import intrinsics_tuple

    fx, fy, cx, cy = intrinsics_tuple(intrinsics)
    return fx / s, fy / s, cx / s, cy / s


# --------------------------------------------------------------------------- the mapper


@dataclass
class FrameRecord:
    """What :class:`SequenceMapper` records per frame and track (the CSV rows)."""

    frame: int
    timestamp: float
    track: str
    free_m3: float
    occupied_m3: float
    integrate_ms: float


@dataclass
class MapperResult:
    """Maps and per-frame records of a finished run."""

    maps: dict[str, Any]
    records: list[FrameRecord]
    extra: dict[str, Any] = field(default_factory=dict)
    frames: int = 0
    elapsed_s: float = 0.0
    resumed_from: int = 0


StepHook = Callable[[int, Any, dict[str, Any], dict[str, Any]], None]


def _default_map_factory(map_config: Any) -> Callable[[], Any]:
    def make() -> Any:
        from pdcmap.mapping import OccupancyMap

        return OccupancyMap(map_config)

    return make


def _default_map_loader(path: Path) -> Any:
    from pdcmap.mapping import OccupancyMap

    return OccupancyMap.load(path)


def _plain(obj: Any) -> Any:
    """JSON-friendly form of configs for fingerprints."""
    import dataclasses

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj


class SequenceMapper:
    """Integrates a sequence into one map per track, with checkpoints and resume.

    Parameters
    ----------
    sequence : pdcmap.data.Sequence
    tracks : list of str
        Fusion strategies (:data:`pdcmap.evaluation.fusion.STRATEGIES`) and/or ``"GT"``.
    map_config : pdcmap.mapping.MapConfig
        Shared by every track (same grid, same sensor model).
    out_dir : str or Path
        Where ``checkpoint/`` lives.
    completion : CompletionSource, optional
        Needed by ``C``, ``RC-quadratic`` and ``RC``.
    fusion : FusionConfig, optional
    save_every : int
        Save every track's map every this many frames (0 = only at the end).
    volume_every : int
        Record free/occupied volume every this many frames (and at the last frame);
        0 = never.
    progress : bool
        Show a tqdm progress bar.
    on_step : callable, optional
        ``on_step(index, frame, maps, extra)`` after each frame; ``extra`` is a
        JSON-serialisable dict saved with checkpoints (curves, for instance).
    map_factory, map_loader : callable, optional
        Make an empty map / load a saved one (default: :class:`OccupancyMap`).
    """

    def __init__(self, sequence: Any, tracks: Iterable[str], map_config: Any, out_dir: str | Path,
                 completion: CompletionSource | None = None, fusion: FusionConfig | None = None,
                 save_every: int = 50, volume_every: int = 1, progress: bool = True,
                 on_step: StepHook | None = None, map_factory: Callable[[], Any] | None = None,
                 map_loader: Callable[[Path], Any] | None = None, fingerprint: dict | None = None):
        self.sequence = sequence
        self.tracks = list(tracks)
        if not self.tracks:
            raise ConfigError("no map to build (empty list of strategies)")
        for t in self.tracks:
            if t != GROUND_TRUTH:
                check_strategy(t)
        if len(set(self.tracks)) != len(self.tracks):
            raise ConfigError(f"track listed twice in {self.tracks}")
        if save_every < 0 or volume_every < 0:
            raise ConfigError("save_every and volume_every must be >= 0")
        self.map_config = map_config
        self.sensor = getattr(map_config, "sensor", None)
        self.out_dir = Path(out_dir)
        self.fusion = fusion or FusionConfig()
        needs = [t for t in self.tracks if t in NEEDS_COMPLETION]
        if needs and completion is None:
            raise ConfigError(f"strategies {', '.join(needs)} need a completion: give a model "
                              "checkpoint, a baseline method or a `pdcmap complete` folder")
        self.completion = CachedCompletion(completion) if completion is not None else None
        self.save_every = int(save_every)
        self.volume_every = int(volume_every)
        self.progress = progress
        self.on_step = on_step
        self.map_factory = map_factory or _default_map_factory(map_config)
        self.map_loader = map_loader or _default_map_loader
        self.fingerprint = {
            "version": STATE_VERSION,
            "tracks": self.tracks,
            "frames": len(sequence),
            "sequence": str(getattr(sequence, "name", "")),
            "map_config": _plain(map_config),
            "fusion": _plain(self.fusion),
            "completion": completion.description if completion is not None and needs else None,
            **(fingerprint or {}),
        }

    # ---------------------------------------------------------------- checkpoints
    @property
    def checkpoint_dir(self) -> Path:
        return self.out_dir / CHECKPOINT_DIR

    def _state_path(self) -> Path:
        return self.checkpoint_dir / STATE_FILE

    def read_state(self) -> dict | None:
        """The last checkpoint's state, or None when there is none."""
        path = self._state_path()
        if not path.is_file():
            return None
        try:
            state = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DataError(path, f"checkpoint state is unreadable ({exc}); delete "
                                  f"{self.checkpoint_dir} to start over") from None
        if state.get("fingerprint") != json.loads(json.dumps(self.fingerprint)):
            old = state.get("fingerprint", {})
            diff = sorted(k for k in set(old) | set(self.fingerprint)
                          if json.dumps(old.get(k)) != json.dumps(_plain(self.fingerprint.get(k))))
            raise ConfigError(f"{path}: the checkpoint was made with other settings ({', '.join(diff)}); "
                              "run without --resume to start over")
        return state

    def save_checkpoint(self, next_frame: int, maps: dict[str, Any], records: list[FrameRecord],
                        extra: dict[str, Any]) -> None:
        """Save every map, then atomically point ``state.json`` at them."""
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        old = self.read_state_files()
        files = {}
        for i, (name, m) in enumerate(maps.items()):
            fname = f"map{i}_{next_frame:06d}.pdcmap"
            m.save(self.checkpoint_dir / fname)
            files[name] = fname
        state = {
            "fingerprint": self.fingerprint,
            "next_frame": int(next_frame),
            "maps": files,
            "records": [r.__dict__ for r in records],
            "extra": extra,
        }
        atomic_write_text(self._state_path(), json.dumps(_plain(state)))
        for fname in old:
            if fname not in files.values():
                (self.checkpoint_dir / fname).unlink(missing_ok=True)

    def discard_checkpoint(self) -> None:
        """Delete ``checkpoint/`` once a run's outputs are safely written."""
        import shutil

        if self.checkpoint_dir.is_dir():
            shutil.rmtree(self.checkpoint_dir, ignore_errors=True)

    def read_state_files(self) -> list[str]:
        path = self._state_path()
        if not path.is_file():
            return []
        try:
            return list(json.loads(path.read_text()).get("maps", {}).values())
        except (OSError, json.JSONDecodeError):
            return []

    # ---------------------------------------------------------------- the loop
    def run(self, resume: bool = False) -> MapperResult:
        """Integrate the remaining frames; returns the final maps.

        Parameters
        ----------
        resume : bool
            Continue from the last checkpoint in ``out_dir`` (a fresh start when there
            is none).
        """
        seq = self.sequence
        n = len(seq)
        if n == 0:
            raise DataError(_sequence_path(seq), "the sequence has no frames")
        if self.completion is not None:
            self.completion.check(seq)
        start, records, extra = 0, [], {}
        state = self.read_state() if resume else None
        if state is not None:
            start = int(state["next_frame"])
            maps = {name: self.map_loader(self.checkpoint_dir / state["maps"][name]) for name in self.tracks}
            records = [FrameRecord(**r) for r in state["records"]]
            extra = state.get("extra", {})
        else:
            maps = {name: self.map_factory() for name in self.tracks}
        t0 = time.perf_counter()
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=n, initial=start, unit="frame", desc=f"mapping {'+'.join(self.tracks)}",
                       dynamic_ncols=True)
        try:
            for i in range(start, n):
                frame = seq[i]
                T = check_frame_pose(seq, i, frame)
                intr = frame.intrinsics
                record_volume = self.volume_every > 0 and ((i + 1) % self.volume_every == 0 or i == n - 1)
                for name in self.tracks:
                    fused = fused_inputs(name, frame, i, self.sensor, self.completion, self.fusion, seq)
                    t1 = time.perf_counter()
                    integrate_fused(maps[name], fused, T, intr, self.fusion)
                    ms = (time.perf_counter() - t1) * 1e3
                    if record_volume:
                        from pdcmap.evaluation.compare import FREE_PROB_EVALUATED

                        records.append(FrameRecord(
                            frame=i, timestamp=float(frame.timestamp), track=name,
                            free_m3=float(maps[name].free_volume(FREE_PROB_EVALUATED)),
                            occupied_m3=float(maps[name].occupied_volume()), integrate_ms=ms))
                if self.on_step is not None:
                    self.on_step(i, frame, maps, extra)
                if bar is not None:
                    bar.update(1)
                done = i + 1
                if done < n and self.save_every and done % self.save_every == 0:
                    self.save_checkpoint(done, maps, records, extra)
            self.save_checkpoint(n, maps, records, extra)
        finally:
            if bar is not None:
                bar.close()
        return MapperResult(maps=maps, records=records, extra=extra, frames=n,
                            elapsed_s=time.perf_counter() - t0, resumed_from=start)


# --------------------------------------------------------------------------- outputs


def records_csv(records: list[FrameRecord]) -> str:
    """Per-frame records as CSV text (columns frame, timestamp, track, free_m3,
    occupied_m3, integrate_ms)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["frame", "timestamp", "track", "free_m3", "occupied_m3", "integrate_ms"])
    for r in records:
        writer.writerow([r.frame, f"{r.timestamp:.6f}", r.track, f"{r.free_m3:.6f}",
                         f"{r.occupied_m3:.6f}", f"{r.integrate_ms:.2f}"])
    return buf.getvalue()


def write_records_csv(path: str | Path, records: list[FrameRecord]) -> None:
    """Write :func:`records_csv` atomically."""
    atomic_write_text(path, records_csv(records))


def map_sequence(sequence: Any, strategy: str, map_config: Any, out_dir: str | Path,
                 completion: CompletionSource | None = None, fusion: FusionConfig | None = None,
                 save_every: int = 50, resume: bool = False, progress: bool = True,
                 map_factory: Callable[[], Any] | None = None,
                 map_loader: Callable[[Path], Any] | None = None,
                 on_step: StepHook | None = None, keep_checkpoint: bool = False) -> MapperResult:
    """Map ``sequence`` with one strategy; writes ``OUT/map.pdcmap`` and ``OUT/frames.csv``.

    Parameters
    ----------
    sequence : pdcmap.data.Sequence
    strategy : str
        A fusion strategy name (or ``"GT"`` for ground-truth depth).
    map_config : pdcmap.mapping.MapConfig
    out_dir : str or Path
    completion : CompletionSource, optional
        Required by ``C``, ``RC-quadratic`` and ``RC``.
    save_every : int
        Checkpoint every this many frames.
    resume : bool
        Continue from the last checkpoint.
    keep_checkpoint : bool
        Keep ``OUT/checkpoint/`` after the run (default: delete it once ``map.pdcmap``
        is written).

    Returns
    -------
    MapperResult
        ``maps[strategy]`` is the final map.
    """
    out_dir = Path(out_dir)
    mapper = SequenceMapper(sequence, [strategy], map_config, out_dir, completion=completion,
                            fusion=fusion, save_every=save_every, volume_every=1, progress=progress,
                            on_step=on_step, map_factory=map_factory, map_loader=map_loader)
    result = mapper.run(resume=resume)
    result.maps[strategy].save(out_dir / "map.pdcmap")
    write_records_csv(out_dir / "frames.csv", result.records)
    if not keep_checkpoint:
        mapper.discard_checkpoint()
    return result


# --------------------------------------------------------------------------- set-up helpers


def auto_origin(sequence: Any, cube_size: float, voxel_size: float,
                scene_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float, float, float]:
    """A map-cube origin (world min corner, m) that centres the cube on the scene.

    The centre is the middle of ``scene_bounds`` when known (a synthetic scene), else
    the mean camera position; the origin is rounded to whole voxels so that maps made
    with the same settings share their grid exactly.
    """
    if scene_bounds is not None:
        centre = 0.5 * (np.asarray(scene_bounds[0], np.float64) + np.asarray(scene_bounds[1], np.float64))
    else:
        poses = np.asarray(sequence.poses, dtype=np.float64)
        t = poses[:, :3, 3] if poses.size else np.zeros((1, 3))
        t = t[np.all(np.isfinite(t), axis=1)]
        if len(t) == 0:
            raise DataError(_sequence_path(sequence), "no frame has a valid pose")
        centre = t.mean(axis=0)
    origin = np.round((centre - 0.5 * cube_size) / voxel_size) * voxel_size
    return tuple(float(v) for v in origin)


def scene_bounds_of(sequence: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """Bounding box (m) of a synthetic sequence's scene, from ``meta.yaml``'s
    ``scene.bounds`` (the rooms; ``scene.ply`` may also hold a far backdrop), or None."""
    meta = getattr(sequence, "meta", None)
    try:
        lo, hi = (np.asarray(b, dtype=np.float64).reshape(3) for b in meta["scene"]["bounds"])
    except (TypeError, KeyError, ValueError):
        return None
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        return None
    return lo, hi


def build_map_config(sequence: Any, preset: str = "interiornet", voxel_size: float | None = None,
                     map_size: float | None = None, origin: tuple[float, float, float] | None = None,
                     **overrides: Any) -> Any:
    """The :class:`MapConfig` for mapping ``sequence`` with a sensor preset.

    Parameters
    ----------
    sequence : pdcmap.data.Sequence
    preset : {"interiornet", "tum"}
        The paper's sensor model for synthetic or TUM data.
    voxel_size, map_size : float, optional
        Metres; default the map's defaults (0.0146 m, 15 m cube).
    origin : (3,) float, optional
        World min corner of the cube; default centred on the scene (see
        :func:`auto_origin`).
    """
    from pdcmap.mapping.config import MapConfig, sensor_preset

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
    if origin is None:
        origin = auto_origin(sequence, config.cube_size, config.voxel_size, scene_bounds_of(sequence))
    return config.with_(origin=tuple(float(v) for v in origin))


def completion_source(completion_dir: str | Path | None = None, checkpoint: str | Path | None = None,
                      method: str | None = None, needed: bool = True) -> CompletionSource | None:
    """The completion source a command asked for.

    Exactly one of a ``pdcmap complete`` folder, a model ``checkpoint`` or a classical
    ``method`` (``ipbasic``/``telea``); with none of them and ``needed``, the shipped
    default model. Returns None when not ``needed`` and nothing was asked for.
    """
    given = [x is not None for x in (completion_dir, checkpoint, method)]
    if sum(given) > 1:
        raise ConfigError("give only one of --completion, --checkpoint and --method")
    if completion_dir is not None:
        return CompletedFolder(completion_dir)
    if method is not None:
        return BaselineCompletion(method)
    if checkpoint is not None or needed:
        return PipelineCompletion.from_checkpoint(checkpoint)
    return None


def write_map_outputs(occupancy_map: Any, out_dir: str | Path, sequence: Any | None = None,
                      section_height: float | None = None, name: str = "map") -> dict[str, Path]:
    """Mesh (PLY) and cross-sections (PNG) of a finished map.

    Cross-sections: horizontal (normal to z) at ``section_height`` (default the mean
    camera height), and vertical ones through the mean camera position along x and y.
    """
    from pdcmap.mapping.cross_section import cross_section, save_cross_section_png
    from pdcmap.mapping.mesh import write_ply

    out_dir = Path(out_dir)
    written: dict[str, Path] = {}
    vertices, faces = occupancy_map.mesh()
    written["mesh"] = write_ply(out_dir / f"{name}_mesh.ply", vertices, faces)
    if sequence is not None:
        poses = np.asarray(sequence.poses, dtype=np.float64)
        centre = poses[:, :3, 3].mean(axis=0)
    else:
        centre = np.asarray(occupancy_map.origin) + 0.5 * occupancy_map.size_voxels * occupancy_map.voxel_size
    if section_height is not None:
        centre = centre.copy()
        centre[2] = float(section_height)
    for axis in "zxy":
        idx = "xyz".index(axis)
        section = cross_section(occupancy_map, axis, float(centre[idx]))
        written[f"section_{axis}"] = save_cross_section_png(
            section, out_dir / f"{name}_section_{axis}.png")
    return written


class FirstFrames:
    """The first ``n`` frames of a sequence (same intrinsics, path and scene mesh).

    Implements the :class:`pdcmap.data.frame.Sequence` interface by delegation.
    """

    def __init__(self, sequence: Any, n: int):
        if n < 1:
            raise ConfigError(f"the number of frames must be >= 1, got {n}")
        self.base = sequence
        self.n = min(int(n), len(sequence))
        self.name = getattr(sequence, "name", "sequence")
        self.path = getattr(sequence, "path", None)

    def __getattr__(self, item: str) -> Any:  # scene_mesh_path, meta, depth_scale, ...
        if item == "base":
            raise AttributeError(item)
        return getattr(self.base, item)

    @property
    def intrinsics(self) -> Any:
        return self.base.intrinsics

    @property
    def has_ground_truth(self) -> bool:
        return self.base.has_ground_truth

    def __len__(self) -> int:
        return self.n

    def load(self, index: int) -> Any:
        if not 0 <= index < self.n:
            raise IndexError(f"frame index {index} out of range for {self.n} frames")
        return self.base.load(index)

    def __getitem__(self, index: int) -> Any:
        i = int(index)
        if i < 0:
            i += self.n
        return self.load(i)

    def __iter__(self):
        for i in range(self.n):
            yield self.load(i)

    @property
    def timestamps(self) -> np.ndarray:
        return np.asarray(self.base.timestamps)[: self.n]

    @property
    def poses(self) -> np.ndarray:
        return np.asarray(self.base.poses)[: self.n]
