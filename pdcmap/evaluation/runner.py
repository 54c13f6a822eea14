"""Map a sequence with one or several fusion strategies: resumable, with progress.

:class:`SequenceMapper` integrates every frame of a sequence into one occupancy map per
*track* (a fusion strategy, or ``"GT"`` for the ground-truth reference map), shares one
completion per frame between the tracks, saves all maps every N frames, and continues an
interrupted run from its last save (``resume=True``) to the same final maps as an
uninterrupted run. :func:`map_sequence` maps with one strategy and writes the map and
its per-frame CSV.

Checkpoints live in ``OUT/checkpoint/``: one map file per track, named by the next
frame to integrate, and ``state.json`` (written last, atomically) pointing at them. A
kill at any moment leaves ``state.json`` naming a complete, consistent set of files.
The state holds the settings of the run and a digest of every integrated frame
(:func:`pdcmap.data.frame.frame_digest` of what the maps were built from: depth, pose
and timestamp, colour when a completion method runs on the frames, ground-truth depth
for the reference map); a resume re-reads those frames and refuses a sequence that
changed since.

Frames whose measurements miss the map cube (a wrong pose, a misplaced ``--origin``;
:func:`~pdcmap.evaluation.frame_fusion.outside_map`), and, when a strategy other than
``R`` is mapped, frames with too little raw depth for their completion to be trusted
(:func:`~pdcmap.evaluation.frame_fusion.raw_depth_problem`), are warned about as they
come (:class:`~pdcmap.data.imageio.DataWarning`, once per frame, the first
:data:`MAX_FRAME_WARNINGS` frames of each kind) and in a summary at the end; a cube
that misses most camera positions is also warned about before mapping starts.

Completions come from a :class:`~pdcmap.completion.sources.CompletionSource`; each frame
goes into each map through :mod:`pdcmap.evaluation.frame_fusion`. The tracks' maps are
independent, so with several tracks a frame is fused for every track first and then
integrated into the maps by a pool of threads (the mapping kernels release the GIL), each
running its kernels on one thread: a few maps of a frame integrate at once instead of one
map's blocks being split over the cores, which leaves most of a frame's work serial. The
maps are the same as with one thread.
"""

from __future__ import annotations

import json
import shutil
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numba
import numpy as np
from tqdm import tqdm

from pdcmap.completion.sources import BeyondRangeSource, CachedCompletion, CompletionSource
from pdcmap.data.frame import Frame, Sequence, frame_digest
from pdcmap.data.imageio import DataWarning
from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.compare import FREE_PROB_EVALUATED, prob_to_log_odds
from pdcmap.evaluation.frame_fusion import (GROUND_TRUTH, check_frame_pose, describe_cube, fused_inputs,
                                            integrate_fused, outside_map, range_floor_source, raw_depth_problem)
from pdcmap.evaluation.fusion import (MIN_TRUSTED_VALID_SHARE, NEEDS_COMPLETION, FusionConfig, check_strategy,
                                      map_config_for_fusion)
from pdcmap.evaluation.outputs import write_records_csv
from pdcmap.evaluation.results import FrameRecord
from pdcmap.io_utils import atomic_write_text, to_plain
from pdcmap.mapping import MapConfig, OccupancyMap

__all__ = ["GROUND_TRUTH", "FrameRecord", "MapperResult", "SequenceMapper", "map_sequence"]

STATE_FILE = "state.json"
CHECKPOINT_DIR = "checkpoint"
STATE_VERSION = 2
#: Frames with a problem (outside the map cube, too little raw depth) are warned about
#: one by one up to this many of each kind (then only counted, and listed in the
#: summary at the end).
MAX_FRAME_WARNINGS = 10


# The frame parts of the resume check, in words.
_PART_WORDS = {"depth": "depth", "T_WC": "pose", "timestamp": "timestamp", "rgb": "colour",
               "depth_gt": "ground-truth depth"}


class _FrameWarnings:
    """The frames of a run with one kind of problem: each warned about as it comes (the
    first :data:`MAX_FRAME_WARNINGS`), all of them in a summary at the end."""

    def __init__(self, location: Any, frames: Iterable[int] = ()):
        self.location = location
        self.frames = [int(k) for k in frames]

    def note(self, index: int, frame: Frame, problem: str) -> None:
        self.frames.append(int(index))
        if len(self.frames) > MAX_FRAME_WARNINGS:
            return
        more = (" (further such frames are counted in the summary at the end)"
                if len(self.frames) == MAX_FRAME_WARNINGS else "")
        warnings.warn(f"{self.location}: frame {index} (timestamp {float(frame.timestamp):.6f}) {problem}{more}",
                      DataWarning, stacklevel=4)

    def summarise(self, n: int, what: str) -> None:
        if not self.frames:
            return
        shown = ", ".join(str(k) for k in self.frames[:10]) + (", ..." if len(self.frames) > 10 else "")
        warnings.warn(f"{self.location}: {len(self.frames)} of {n} frames {what.format(frames=shown)}",
                      DataWarning, stacklevel=4)


@dataclass
class MapperResult:
    """Maps and per-frame records of a finished run.

    ``frames_outside`` lists the frames whose measurements missed the map cube
    (:func:`~pdcmap.evaluation.frame_fusion.outside_map`), ``frames_sparse_depth``
    those with too little raw depth for their completion to be trusted
    (:func:`~pdcmap.evaluation.frame_fusion.raw_depth_problem`; only checked when a
    strategy other than ``R`` is mapped).
    """

    maps: dict[str, OccupancyMap]
    records: list[FrameRecord]
    extra: dict[str, Any] = field(default_factory=dict)
    frames: int = 0
    elapsed_s: float = 0.0
    resumed_from: int = 0
    frames_outside: list[int] = field(default_factory=list)
    frames_sparse_depth: list[int] = field(default_factory=list)


#: ``on_step(index, frame, maps, extra)``: called after each frame (see :class:`SequenceMapper`).
StepHook = Callable[[int, Frame, dict[str, OccupancyMap], dict[str, Any]], None]


def _default_map_factory(map_config: MapConfig, fusion: FusionConfig) -> Callable[[str], OccupancyMap]:
    """Makes each track's empty map, with the free-only cap only where the track needs it."""
    def make(track: str) -> OccupancyMap:
        return OccupancyMap(map_config_for_fusion(map_config, fusion, track))

    return make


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
    free_prob : float
        Occupancy probability below which a voxel counts as free in the recorded volumes
        (``FrameRecord.free_m3``); the protocols pass their
        ``EvaluationConfig.evaluated_free_prob`` so that ``frames.csv`` and
        ``results.json`` agree.
    progress : bool
        Show a tqdm progress bar.
    on_step : callable, optional
        ``on_step(index, frame, maps, extra)`` after each frame; ``extra`` is a
        JSON-serialisable dict saved with checkpoints (curves, for instance).
    map_factory, map_loader : callable, optional
        Make an empty map / load a saved one (default: :class:`OccupancyMap`).
    threads : int, optional
        Maps integrated at once (each with one kernel thread); default: numba's thread
        count for the calling thread (``NUMBA_NUM_THREADS``, the CPU count, unless
        ``numba.set_num_threads`` lowered it), at most the number of tracks. 1 =
        one map at a time, its kernels on every thread.
    beyond_range : BeyondRangeSource, optional
        The classifier of the fusion's range floor (``FusionConfig.range_floor``);
        default: ``fusion.range_classifier`` loaded when a track is ``C`` or ``RC`` and
        the floor is on.
    """

    def __init__(self, sequence: Sequence, tracks: Iterable[str], map_config: MapConfig, out_dir: str | Path,
                 completion: CompletionSource | None = None, fusion: FusionConfig | None = None,
                 save_every: int = 50, volume_every: int = 1, free_prob: float = FREE_PROB_EVALUATED,
                 progress: bool = True, on_step: StepHook | None = None,
                 map_factory: Callable[[], OccupancyMap] | None = None,
                 map_loader: Callable[[Path], OccupancyMap] | None = None, fingerprint: dict | None = None,
                 threads: int | None = None, beyond_range: BeyondRangeSource | None = None):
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
        self.fusion = fusion or FusionConfig()
        map_config = map_config_for_fusion(map_config, self.fusion)  # the free-only cap of the rule
        self.map_config = map_config
        self.sensor = map_config.sensor
        self.out_dir = Path(out_dir)
        needs = [t for t in self.tracks if t in NEEDS_COMPLETION]
        if needs and completion is None:
            raise ConfigError(f"strategies {', '.join(needs)} need a completion: give a model "
                              "checkpoint, a baseline method or a `pdcmap complete` folder")
        self.completion = CachedCompletion(completion) if completion is not None else None
        if beyond_range is None:  # a completion folder may hold the classifier's probabilities
            beyond_range = range_floor_source(self.fusion, self.tracks, completion)
        self.beyond_range = beyond_range
        self.save_every = int(save_every)
        self.volume_every = int(volume_every)
        prob_to_log_odds(free_prob)  # raises ConfigError outside (0, 1)
        self.free_prob = float(free_prob)
        self.progress = progress
        self.on_step = on_step
        # map_factory() makes every track's map; by default each track gets the cap it needs.
        self._make_map = ((lambda track: map_factory()) if map_factory is not None
                          else _default_map_factory(map_config, self.fusion))
        self.map_loader = map_loader or OccupancyMap.load
        if threads is not None and (int(threads) != threads or threads < 1):
            raise ConfigError(f"threads must be an integer >= 1, got {threads!r}")
        self.threads = min(len(self.tracks), int(threads) if threads is not None else numba.get_num_threads())
        # What the maps are built from, so what a resume must find unchanged.
        self.digest_parts = ["depth", "T_WC", "timestamp"]
        if needs:
            self.digest_parts.append("rgb")  # a completion method reads the colour too
        if GROUND_TRUTH in self.tracks:
            self.digest_parts.append("depth_gt")
        self.fingerprint = {
            "version": STATE_VERSION,
            "tracks": self.tracks,
            "frames": len(sequence),
            "sequence": str(sequence.name),
            "map_config": to_plain(map_config),
            "fusion": to_plain(self.fusion),
            "free_prob": self.free_prob,
            "frame_digest_parts": self.digest_parts,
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
        problem = state_problem(state, self.tracks, len(self.sequence))
        fingerprint = state.get("fingerprint") if isinstance(state, dict) else None
        if isinstance(fingerprint, dict) and fingerprint != json.loads(json.dumps(self.fingerprint)):
            diff = sorted(k for k in set(fingerprint) | set(self.fingerprint)
                          if json.dumps(fingerprint.get(k)) != json.dumps(to_plain(self.fingerprint.get(k))))
            raise ConfigError(f"{path}: the checkpoint was made with other settings ({', '.join(diff)}); "
                              "run without --resume to start over")
        if problem is not None:
            raise DataError(path, f"checkpoint state is not one pdcmap wrote ({problem}); delete "
                                  f"{self.checkpoint_dir} to start over")
        return state

    def save_checkpoint(self, next_frame: int, maps: dict[str, OccupancyMap], records: list[FrameRecord],
                        extra: dict[str, Any], frame_digests: list[str],
                        frames_outside: list[int] | None = None,
                        frames_sparse_depth: list[int] | None = None) -> None:
        """Save every map, then atomically point ``state.json`` at them.

        ``frame_digests`` are the :func:`~pdcmap.data.frame.frame_digest` of frames
        ``0 .. next_frame - 1`` (of :attr:`digest_parts`), checked on resume;
        ``frames_outside`` and ``frames_sparse_depth`` the frames so far that missed
        the map cube or had too little raw depth.
        """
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
            "frame_digests": list(frame_digests[:next_frame]),
            "frames_outside": [int(k) for k in frames_outside or [] if k < next_frame],
            "frames_sparse_depth": [int(k) for k in frames_sparse_depth or [] if k < next_frame],
        }
        atomic_write_text(self._state_path(), json.dumps(to_plain(state)))
        for fname in old:
            if fname not in files.values():
                (self.checkpoint_dir / fname).unlink(missing_ok=True)

    def discard_checkpoint(self) -> None:
        """Delete ``checkpoint/`` once a run's outputs are safely written."""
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

    def check_integrated_frames(self, state: dict) -> list[str]:
        """The digests of the frames the checkpoint ``state`` integrated, after checking
        that the sequence still holds those frames.

        Raises
        ------
        DataError
            A frame before the checkpoint's next frame differs from the one integrated
            (the sequence was regenerated or edited since), or the state lacks digests.
        """
        start = int(state["next_frame"])
        digests = state.get("frame_digests")
        if not isinstance(digests, list) or len(digests) != start:
            raise DataError(self._state_path(), "the checkpoint does not record the frames it integrated; "
                                                f"run without --resume to start over (or delete {self.checkpoint_dir})")
        seq = self.sequence
        frames = range(start)
        if self.progress:
            frames = tqdm(frames, unit="frame", desc="checking the integrated frames", dynamic_ncols=True)
        for k in frames:
            frame = seq[k]
            if frame_digest(frame, self.digest_parts) != digests[k]:
                words = [_PART_WORDS.get(p, p) for p in self.digest_parts]
                raise DataError(seq.location,
                                f"frame {k} (timestamp {float(frame.timestamp):.6f}) is not the frame the checkpoint "
                                f"in {self.checkpoint_dir} integrated (its {', '.join(words[:-1])} or {words[-1]} "
                                "changed: the sequence was changed since the run was interrupted); run without "
                                "--resume to start over")
        return list(digests)

    # ------------------------------------------------------- frames outside the map
    def warn_if_cube_misplaced(self) -> None:
        """Warn before mapping when most camera positions lie outside the map cube."""
        try:
            positions = np.asarray(self.sequence.poses, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
        except (TypeError, ValueError):  # a frame without a pose: check_frame_pose names it
            return
        positions = positions[np.all(np.isfinite(positions), axis=1)]
        outside = int((~self.map_config.contains(positions)).sum())
        if len(positions) and outside > len(positions) / 2:
            m = np.median(positions, axis=0)
            warnings.warn(f"{self.sequence.location}: {outside} of {len(positions)} camera positions (median at "
                          f"({m[0]:.2f}, {m[1]:.2f}, {m[2]:.2f}) m) lie outside the map cube "
                          f"{describe_cube(self.map_config)}: their frames will be lost; check the poses, "
                          "--origin and --map-size", DataWarning, stacklevel=3)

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
            raise DataError(seq.location, "the sequence has no frames")
        if self.completion is not None:
            self.completion.check(seq)
        start, records, extra, digests = 0, [], {}, []
        outside, sparse = _FrameWarnings(seq.location), _FrameWarnings(seq.location)
        state = self.read_state() if resume else None
        if state is not None:
            digests = self.check_integrated_frames(state)
            start = int(state["next_frame"])
            outside = _FrameWarnings(seq.location, state.get("frames_outside", []))
            sparse = _FrameWarnings(seq.location, state.get("frames_sparse_depth", []))
            maps = {name: self.map_loader(self.checkpoint_dir / state["maps"][name]) for name in self.tracks}
            records = [FrameRecord(**r) for r in state["records"]]
            extra = state.get("extra", {})
        else:
            maps = {name: self._make_map(name) for name in self.tracks}
        cube = describe_cube(self.map_config)
        check_depth = any(t not in ("R", GROUND_TRUTH) for t in self.tracks)  # a completion or fill is used
        if start < n:
            self.warn_if_cube_misplaced()
        t0 = time.perf_counter()
        pool = _TrackPool(self.threads) if self.threads > 1 else None
        bar = None
        if self.progress:
            bar = tqdm(total=n, initial=start, unit="frame", desc=f"mapping {'+'.join(self.tracks)}",
                       dynamic_ncols=True)
        try:
            for i in range(start, n):
                frame = seq[i]
                T = check_frame_pose(seq, i, frame)
                intr = frame.intrinsics
                reason = outside_map(self.map_config, frame.depth, T, intr)
                if reason is not None:
                    outside.note(i, frame, f"is outside the map ({reason} {cube}): its measurements are lost")
                reason = raw_depth_problem(frame.depth) if check_depth else None
                if reason is not None:
                    sparse.note(i, frame, reason)
                record_volume = self.volume_every > 0 and ((i + 1) % self.volume_every == 0 or i == n - 1)
                # The completion source is not shared between threads: fuse first.
                fused = {name: fused_inputs(name, frame, i, self.sensor, self.completion, self.fusion, seq,
                                            self.beyond_range)
                         for name in self.tracks}
                jobs = [(maps[name], fused[name], T, intr, self.fusion) for name in self.tracks]
                times = pool.map(jobs) if pool is not None else [_timed_integrate(*job) for job in jobs]
                if record_volume:
                    for name, ms in zip(self.tracks, times):
                        records.append(FrameRecord(
                            frame=i, timestamp=float(frame.timestamp), track=name,
                            free_m3=float(maps[name].free_volume(self.free_prob)),
                            occupied_m3=float(maps[name].occupied_volume()), integrate_ms=ms))
                digests.append(frame_digest(frame, self.digest_parts))
                if self.on_step is not None:
                    self.on_step(i, frame, maps, extra)
                if bar is not None:
                    bar.update(1)
                done = i + 1
                if done < n and self.save_every and done % self.save_every == 0:
                    self.save_checkpoint(done, maps, records, extra, digests, outside.frames, sparse.frames)
            self.save_checkpoint(n, maps, records, extra, digests, outside.frames, sparse.frames)
        finally:
            if pool is not None:
                pool.close()
            if bar is not None:
                bar.close()
        outside.summarise(n, f"fell outside the map cube {cube} (frames {{frames}}): their measurements are "
                             "missing from the map; check the poses, --origin and --map-size")
        sparse.summarise(n, "had too little valid raw depth for their completion to be trusted (frames {frames}; "
                            f"< {100 * MIN_TRUSTED_VALID_SHARE:g} % of their pixels, or none: those are integrated "
                            "as R, not at all)")
        return MapperResult(maps=maps, records=records, extra=extra, frames=n,
                            elapsed_s=time.perf_counter() - t0, resumed_from=start, frames_outside=outside.frames,
                            frames_sparse_depth=sparse.frames)


def _timed_integrate(occupancy_map: OccupancyMap, fused, T_WC: np.ndarray, intrinsics, fusion: FusionConfig) -> float:
    """Integrate one fused frame (:func:`integrate_fused`); returns the wall time (ms)."""
    t1 = time.perf_counter()
    integrate_fused(occupancy_map, fused, T_WC, intrinsics, fusion)
    return (time.perf_counter() - t1) * 1e3


class _TrackPool:
    """Threads that integrate one frame into several maps at once, each running the
    mapping kernels on one numba thread (numba's thread count is per calling thread)."""

    def __init__(self, threads: int):
        self._executor = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="pdcmap-map",
                                            initializer=numba.set_num_threads, initargs=(1,))
        self._last_ms: list[float] = []

    def map(self, jobs: list[tuple]) -> list[float]:
        """Run :func:`_timed_integrate` on every job; their times (ms), in order. The
        first failure is raised after all jobs have stopped (no map is left mid-frame
        while the caller saves)."""
        # Longest first (by the last frame's times), so that no slow map starts last.
        order = range(len(jobs))
        if len(self._last_ms) == len(jobs):
            order = sorted(order, key=lambda k: -self._last_ms[k])
        futures: list = [None] * len(jobs)
        for k in order:
            futures[k] = self._executor.submit(_timed_integrate, *jobs[k])
        errors = [f.exception() for f in futures]
        for error in errors:
            if error is not None:
                raise error
        self._last_ms = [f.result() for f in futures]
        return self._last_ms

    def close(self) -> None:
        self._executor.shutdown(wait=True)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


#: The type check of each :class:`FrameRecord` field as ``state.json`` holds it.
_RECORD_FIELDS: dict[str, Callable[[Any], bool]] = {
    "frame": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
    "timestamp": _is_number, "track": lambda v: isinstance(v, str),
    "free_m3": _is_number, "occupied_m3": _is_number, "integrate_ms": _is_number,
}


def state_problem(state: Any, tracks: list[str], n_frames: int) -> str | None:
    """What is wrong with a checkpoint's ``state.json`` content for a run of ``tracks``
    over ``n_frames`` frames, in words; None when nothing is.

    A state names the next frame to integrate (0..``n_frames``), one map file per
    track, the per-frame records so far (each a :class:`FrameRecord` of a frame before
    the next one, of one of the tracks) and an ``extra`` dict.
    """
    if not isinstance(state, dict):
        return f"a JSON {type(state).__name__}, not an object"
    missing = [k for k in ("fingerprint", "next_frame", "maps", "records") if k not in state]
    if missing:
        return f"no {', '.join(repr(k) for k in missing)}"
    if not isinstance(state["fingerprint"], dict):
        return "'fingerprint' is not an object"
    nxt = state["next_frame"]
    if not (isinstance(nxt, int) and not isinstance(nxt, bool) and 0 <= nxt <= n_frames):
        return f"'next_frame' is {nxt!r}, not a frame number from 0 to {n_frames}"
    maps = state["maps"]
    if not isinstance(maps, dict):
        return "'maps' is not an object"
    for track in tracks:
        if not isinstance(maps.get(track), str) or not maps[track]:
            return f"'maps' names no file for {track!r}"
    if not isinstance(state["records"], list):
        return "'records' is not a list"
    for k, record in enumerate(state["records"]):
        if not isinstance(record, dict) or set(record) != set(_RECORD_FIELDS):
            return f"record {k} does not have the fields {', '.join(_RECORD_FIELDS)}"
        bad = [name for name, ok in _RECORD_FIELDS.items() if not ok(record[name])]
        if bad:
            return f"record {k} has a bad {', '.join(bad)}"
        if record["frame"] >= nxt or record["track"] not in tracks:
            return f"record {k} is of frame {record['frame']}, track {record['track']!r}: not of this run so far"
    if not isinstance(state.get("extra", {}), dict):
        return "'extra' is not an object"
    return None


def map_sequence(sequence: Sequence, strategy: str, map_config: MapConfig, out_dir: str | Path,
                 completion: CompletionSource | None = None, fusion: FusionConfig | None = None,
                 save_every: int = 50, resume: bool = False, progress: bool = True,
                 map_factory: Callable[[], OccupancyMap] | None = None,
                 map_loader: Callable[[Path], OccupancyMap] | None = None,
                 on_step: StepHook | None = None, keep_checkpoint: bool = False,
                 free_prob: float = FREE_PROB_EVALUATED) -> MapperResult:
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
    free_prob : float
        Threshold of the free volume recorded in ``frames.csv`` (DESIGN §3.7's
        evaluated threshold by default).

    Returns
    -------
    MapperResult
        ``maps[strategy]`` is the final map.
    """
    out_dir = Path(out_dir)
    mapper = SequenceMapper(sequence, [strategy], map_config, out_dir, completion=completion,
                            fusion=fusion, save_every=save_every, volume_every=1, free_prob=free_prob,
                            progress=progress,
                            on_step=on_step, map_factory=map_factory, map_loader=map_loader)
    result = mapper.run(resume=resume)
    result.maps[strategy].save(out_dir / "map.pdcmap")
    write_records_csv(out_dir / "frames.csv", result.records)
    if not keep_checkpoint:
        mapper.discard_checkpoint()
    return result
