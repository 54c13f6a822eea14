"""Evaluation on real data without ground truth: hide real depth, complete it, score it.

A real sequence's raw depth is the only truth it has, so :func:`evaluate_real` hides
some of it (:mod:`pdcmap.data.hide`: a range cut, holes transplanted from other frames,
synthetic hole shapes) and measures what comes back, per *hide mode*:

1. **Completion scores** on the hidden pixels (they have real depth): every completion
   method runs on the frames with the hidden pixels removed
   (:class:`~pdcmap.data.hide.HiddenSequence`), and
   :func:`pdcmap.completion.evaluate.evaluate_completion` scores it against the full
   raw depth -- its ``holes`` region is exactly the hidden pixels, since the hidden
   frame's "ground truth" is the raw depth -- overall, per bin of the true depth,
   with an error histogram and a reliability curve of its sigma.
2. **Map scores**: :func:`pdcmap.evaluation.protocol.evaluate` on the same hidden
   sequence builds the reference map from the full raw depth of every frame (its
   ground-truth track) and one map per strategy from the hidden frames, with the
   thresholds of DESIGN §3.7. The reference has holes itself (raw depth does), so the
   free space of each strategy is split three ways against it
   (:func:`pdcmap.evaluation.compare.free_space_breakdown`): *correct* (free in the
   reference), *incorrect* (the reference observed that space and did not find it
   free: occupied, or not confidently free) and *outside the reference* (never
   observed by it: neither right nor wrong, reported apart). Mesh accuracy is measured
   against the reference map's mesh.

Nothing hidden reaches a completion method: the methods and the map's completion only
ever see the hidden frames (a ``pdcmap complete`` folder, made from the full frames,
is refused). Masks are reproducible from the seed.

Output folder: ``results.json`` (a :class:`~pdcmap.evaluation.results.RealEvaluationResult`),
and per mode ``<mode>/completion.json`` (its completion scores) and ``<mode>/map/`` (the
``evaluate`` run: maps, meshes, cross-sections, its own ``results.json``) with
``<mode>/map_scores.json``. Each of these is written when its part is done, so an
interrupted run resumes (``resume=True``) at the part it was in, and the mapping within
a part from its last checkpoint. :func:`pdcmap.evaluation.report.write_real_report`
turns the folder into a report.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pdcmap.completion.evaluate import CompletionEvalConfig, evaluate_completion
from pdcmap.completion.metrics import (
    RELIABILITY_LEVELS,
    CompletionMetrics,
    error_histogram,
    reliability_curve,
)
from pdcmap.completion.sources import CompletedFolder, CompletionSource, MethodCompletion
from pdcmap.data.frame import Sequence, validate_pose
from pdcmap.data.hide import HiddenSequence, HideConfig, HideMode, measured
from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.compare import free_space_breakdown
from pdcmap.evaluation.outputs import safe_name
from pdcmap.evaluation.protocol import MAPS_DIR, EvaluationConfig, evaluate
from pdcmap.evaluation.results import (
    EvaluationResult,
    HiddenDepthScores,
    HideModeResult,
    RealEvaluationResult,
    RealReferenceScores,
    RealStrategyScores,
)
from pdcmap.io_utils import atomic_write_text, to_plain
from pdcmap.mapping import MapConfig, OccupancyMap

#: Depth bins (m) of the per-depth completion scores.
DEPTH_BINS: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, math.inf)
#: Bin width (m) of the error histograms.
HISTOGRAM_BIN_M = 0.05
COMPLETION_FILE = "completion.json"
MAP_DIR = "map"
MAP_SCORES_FILE = "map_scores.json"

DEFINITIONS = {
    "hidden pixels": "measured raw depth withheld from every completion method by the hide mode; the raw "
                     "depth there is the truth the completion is scored against",
    "completion errors": "completed minus raw depth on the hidden pixels (m), pooled over the scored frames; "
                         "an unfilled pixel counts as depth 0; delta_1_25 = share with max(p/g, g/p) < 1.25; "
                         "within_ksigma = share with |error| <= k sigma; AUSE as DESIGN 2.4 (random = "
                         "no information)",
    "reference": "the map of the full raw depth of every frame (same mapper, poses and parameters)",
    "free": "p < 0.04 % in a strategy's map, p < 3 % in the reference (DESIGN 3.7)",
    "correct_free_m3": "free in the strategy's map and in the reference",
    "incorrect_free_m3": "free in the strategy's map where the reference observed space that it does not "
                         "find free (occupied, or observed but above its free threshold)",
    "incorrect_occupied_m3": "the part of incorrect_free_m3 where the reference is occupied (o > 0)",
    "free_outside_reference_m3": "free in the strategy's map where the reference never looked: neither right "
                                 "nor wrong (beyond walls, or in the reference's own holes)",
    "mesh_accuracy_m": "mean distance from points on the reference map's mesh to the strategy's mesh",
}


@dataclass
class RealEvaluationConfig:
    """Settings of :func:`evaluate_real`.

    Attributes
    ----------
    modes : list of HideMode
        Hide modes, each scored apart; the first is the primary one (the top-level
        numbers of ``results.json``).
    map_modes : list of str or None
        Names of the modes to build maps for (None: all; empty: none, completion only).
    seed : int
        Seed of the hide masks (and of the AUSE's random order).
    stride : int
        Score the completion on every ``stride``-th frame (the maps use every frame).
    max_frames : int or None
        Score at most this many frames (after ``stride``).
    depth_bins : tuple of float
        Edges (m) of the per-depth completion scores.
    max_pixels : int or None
        Pixels kept per method and region for AUSE, histograms and reliability curves
        (a uniform subsample beyond it).
    min_hidden_pixels : int
        A mode that hides fewer pixels in the scored frames is an error.
    histogram_limit_m : float
        The error histograms span +- this (m), in bins of :data:`HISTOGRAM_BIN_M`.
    hide : HideConfig
    evaluation : EvaluationConfig
        The map part: strategies (default R and RC), fusion, thresholds, mesh samples,
        curves, checkpoints, cross-sections.
    """

    modes: list[HideMode] = field(default_factory=lambda: [HideMode("range", 3.0)])
    map_modes: list[str] | None = None
    seed: int = 0
    stride: int = 1
    max_frames: int | None = None
    depth_bins: tuple[float, ...] = DEPTH_BINS
    max_pixels: int | None = 1_000_000
    min_hidden_pixels: int = 100
    histogram_limit_m: float = 4.0
    hide: HideConfig = field(default_factory=HideConfig)
    evaluation: EvaluationConfig = field(default_factory=lambda: EvaluationConfig(strategies=["R", "RC"]))

    def __post_init__(self) -> None:
        if not self.modes:
            raise ConfigError("no hide mode given (e.g. a range cut)")
        names = [m.name for m in self.modes]
        if len(set(names)) != len(names):
            raise ConfigError(f"hide mode given twice in {names}")
        if self.map_modes is not None:
            unknown = [m for m in self.map_modes if m not in names]
            if unknown:
                raise ConfigError(f"map modes {unknown} are not among the hide modes {names}")
        if self.stride < 1 or (self.max_frames is not None and self.max_frames < 1):
            raise ConfigError(f"stride and max_frames must be >= 1, got {self.stride}, {self.max_frames}")
        if self.min_hidden_pixels < 1 or self.histogram_limit_m <= 0:
            raise ConfigError("min_hidden_pixels must be >= 1 and histogram_limit_m > 0")

    @property
    def mapped(self) -> list[HideMode]:
        """The modes to map, in the order given."""
        if self.map_modes is None:
            return list(self.modes)
        return [m for m in self.modes if m.name in self.map_modes]


def check_poses(sequence: Sequence) -> None:
    """A :class:`DataError` unless every frame of ``sequence`` has a valid camera pose."""
    where = sequence.location
    try:
        poses = np.asarray(sequence.poses, dtype=np.float64)
    except (TypeError, ValueError):
        poses = None
    if poses is None or poses.shape != (len(sequence), 4, 4):
        raise DataError(where, "not every frame has a camera pose; the maps of evaluate-real need one per frame "
                               "(TUM groundtruth.txt, a trajectory file, /tf in a bag)")
    for i, T in enumerate(poses):
        try:
            validate_pose(T, where=f"frame {i}")
        except ValueError as exc:
            raise DataError(where, f"{exc}; the maps of evaluate-real need a valid pose for every frame") from None


def scored_frames(n: int, stride: int, max_frames: int | None) -> list[int]:
    """Indices of the frames whose completion is scored: every ``stride``-th, at most
    ``max_frames`` (the frames :func:`~pdcmap.completion.evaluate.evaluate_completion`
    takes with the same settings)."""
    idx = list(range(0, n, stride))
    return idx[:max_frames] if max_frames is not None else idx


def hidden_statistics(hidden: HiddenSequence, frames: list[int], min_pixels: int) -> dict[str, Any]:
    """Measured and hidden pixel counts over ``frames``, checked against ``min_pixels``.

    Raises
    ------
    DataError
        The frames have (almost) no measured depth, or the mode hides fewer than
        ``min_pixels`` of it (a range cut beyond every depth, for instance).
    """
    seq = hidden.base
    n_measured = n_hidden = 0
    deepest = 0.0
    for i in frames:
        frame = seq.load(i)
        ok = measured(frame.depth)
        n_measured += int(ok.sum())
        if ok.any():
            deepest = max(deepest, float(frame.depth[ok].max()))
        n_hidden += int(hidden.hidden_mask(i, frame).sum())
    where = seq.location
    if n_measured < min_pixels:
        raise DataError(where, f"only {n_measured} pixels with valid depth in the {len(frames)} frames scored: "
                               "too little real depth to hide any")
    if n_hidden < min_pixels:
        why = (f"no measurement lies beyond {hidden.mode.range_m:g} m (the deepest is {deepest:.2f} m); "
               "choose a shorter cut" if hidden.mode.kind == "range" and n_hidden == 0 else
               f"at least {min_pixels} are needed to score a completion")
        raise DataError(where, f"hide mode {hidden.mode.name} hides {n_hidden} of {n_measured} measured pixels "
                               f"in the {len(frames)} frames scored: {why}")
    return {"frames": len(frames), "measured_pixels": n_measured, "hidden_pixels": n_hidden,
            "hidden_share": n_hidden / n_measured}


def _number(v: Any) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)


def _depth_scores(m: Mapping[str, Any]) -> dict[str, Any]:
    return {"n_pixels": int(m["n_pixels"]), "rmse_m": _number(m["rmse"]), "mae_m": _number(m["mae"]),
            "delta_1_25": _number(m["delta_1.25"]), "within_1sigma": _number(m.get("calib_1sigma")),
            "within_2sigma": _number(m.get("calib_2sigma"))}


def hidden_depth_scores(holes: CompletionMetrics, measured_pixels: CompletionMetrics,
                        by_depth: list[dict[str, Any]], ms_per_frame: float | None,
                        histogram_limit_m: float) -> HiddenDepthScores:
    """The :class:`HiddenDepthScores` of one method from its pooled accumulators."""
    m = holes.result()
    errors, sigma = holes.pooled_errors, holes.pooled_sigma
    return HiddenDepthScores(
        hole_rmse_m=_number(m["rmse"]), hole_mae_m=_number(m["mae"]), delta_1_25=_number(m["delta_1.25"]),
        within_1sigma=_number(m.get("calib_1sigma")), within_2sigma=_number(m.get("calib_2sigma")),
        within_3sigma=_number(m.get("calib_3sigma")), ause_rmse=_number(m.get("ause_rmse")),
        ause_rmse_random=_number(m.get("ause_rmse_random")), ause_mae=_number(m.get("ause_mae")),
        mean_sigma_m=_number(m.get("mean_sigma")),
        median_error_m=float(np.median(errors)) if errors.size else None,
        coverage=_number(m["coverage"]), n_pixels=int(m["n_pixels"]), n_frames=int(m["n_frames"]),
        measured_rmse_m=_number(measured_pixels.result()["rmse"]), ms_per_frame=ms_per_frame,
        by_depth=[{"depth_m": b["depth_m"], **_depth_scores(b)} for b in by_depth],
        histogram=error_histogram(errors, histogram_limit_m,
                                  max(1, int(round(2 * histogram_limit_m / HISTOGRAM_BIN_M)))),
        reliability={"nominal": list(RELIABILITY_LEVELS),
                     "observed": [_number(v) for v in reliability_curve(errors, sigma)] if errors.size
                     else [None] * len(RELIABILITY_LEVELS)},
    )


def score_completion(hidden: HiddenSequence, methods: Mapping[str, MethodCompletion],
                     config: RealEvaluationConfig, progress: bool = True) -> dict[str, HiddenDepthScores]:
    """Score every method on the hidden pixels of the frames :func:`scored_frames` picks."""
    eval_config = CompletionEvalConfig(seed=config.seed, max_pixels=config.max_pixels, stride=config.stride,
                                       max_frames=config.max_frames, depth_bins=config.depth_bins)
    ev = evaluate_completion([hidden], {name: src.completer for name, src in methods.items()}, eval_config,
                             progress=progress)
    out = {}
    for name, res in ev.methods.items():
        ms = 1000.0 * res.seconds / res.n_frames if res.n_frames else None
        out[name] = hidden_depth_scores(res.regions["holes"], res.regions["valid"], res.bin_metrics(), ms,
                                        config.histogram_limit_m)
    return out


def map_scores(run: EvaluationResult, map_dir: Path, config: EvaluationConfig
               ) -> tuple[dict[str, RealStrategyScores], RealReferenceScores]:
    """Split each strategy's free space against the reference (maps saved by ``evaluate``)."""
    maps_dir = map_dir / MAPS_DIR
    reference = OccupancyMap.load(maps_dir / "reference.pdcmap")
    scores: dict[str, RealStrategyScores] = {}
    for name, s in run.strategies.items():
        b = free_space_breakdown(OccupancyMap.load(maps_dir / f"{safe_name(name)}.pdcmap"), reference,
                                 evaluated_prob=config.evaluated_free_prob,
                                 reference_prob=config.reference_free_prob)
        incorrect = b.free_in_occupied_m3 + b.free_in_uncertain_m3
        scores[name] = RealStrategyScores(
            correct_free_m3=b.correct_free_m3, incorrect_free_m3=incorrect,
            incorrect_occupied_m3=b.free_in_occupied_m3, free_outside_reference_m3=b.free_in_unknown_m3,
            free_m3=b.evaluated_free_m3, occupied_m3=s.occupied_m3,
            incorrect_share=incorrect / b.correct_free_m3 if b.correct_free_m3 > 0 else None,
            mesh_accuracy_m=s.mesh_accuracy_m, mesh_accuracy_eval_to_ref_m=s.mesh_accuracy_eval_to_ref_m,
            mesh_faces=s.mesh_faces)
    if "R" in scores and scores["R"].correct_free_m3 > 0:
        for entry in scores.values():
            entry.correct_vs_R = entry.correct_free_m3 / scores["R"].correct_free_m3
    ref = RealReferenceScores(free_m3=run.reference.free_m3, observed_m3=float(reference.observed_volume()),
                              occupied_m3=run.reference.occupied_m3, mesh_faces=run.reference.mesh_faces)
    return scores, ref


def _read_part(path: Path, fingerprint: dict[str, Any]) -> dict[str, Any] | None:
    """A finished part written earlier with the same settings, or None."""
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if data.get("fingerprint") == json.loads(json.dumps(to_plain(fingerprint))) else None


def _write_part(path: Path, fingerprint: dict[str, Any], content: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(to_plain({"fingerprint": fingerprint, **content}), indent=1))


def _scores_from_json(data: dict[str, Any]) -> dict[str, HiddenDepthScores]:
    return {name: HiddenDepthScores(**entry) for name, entry in data.items()}


def evaluate_real(sequence: Sequence, map_config: MapConfig | None, out_dir: str | Path,
                  methods: Mapping[str, MethodCompletion], map_completion: CompletionSource | None = None,
                  config: RealEvaluationConfig | None = None, resume: bool = False,
                  progress: bool = True) -> RealEvaluationResult:
    """Hide real depth, complete it, and score the completions and the maps.

    Parameters
    ----------
    sequence : pdcmap.data.Sequence
        Raw depth (and poses, for the maps); any ground truth it carries is ignored.
    map_config : pdcmap.mapping.MapConfig or None
        Grid and sensor model of the reference and every strategy (None only when no
        mode is mapped).
    out_dir : str or Path
    methods : mapping of str to MethodCompletion
        The completion methods to score (e.g. ``network``, ``nearest``, ``telea``,
        ``ipbasic``); may be empty when only maps are wanted.
    map_completion : CompletionSource, optional
        The completion of the strategies that need one (``RC`` ...); run on the hidden
        frames. A :class:`CompletedFolder` is refused: it holds completions of the full
        frames, which have seen the hidden depth.
    config : RealEvaluationConfig, optional
    resume : bool
        Reuse the parts an interrupted run finished with the same settings, and resume
        its mapping from the last checkpoint.
    progress : bool

    Returns
    -------
    RealEvaluationResult
        Also written to ``out_dir/results.json``.

    Raises
    ------
    DataError
        No frames, too little valid depth to hide, a mode that hides nothing (a cut
        beyond every depth), or (when mapping) a frame without a valid pose.
    ConfigError
        A completion folder as the map's completion, or nothing to do.
    """
    config = config or RealEvaluationConfig()
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    if len(sequence) == 0:
        raise DataError(sequence.location, "the sequence has no frames")
    if isinstance(map_completion, CompletedFolder):
        raise ConfigError("evaluate-real completes the frames with their depth hidden itself; a `pdcmap complete` "
                          "folder holds completions of the full frames, which saw the hidden depth: give "
                          "--checkpoint or --method instead of --completion")
    mapped = config.mapped
    if not methods and not mapped:
        raise ConfigError("nothing to do: no completion method to score and no hide mode to map")
    if mapped:
        if map_config is None:
            raise ConfigError("a map configuration is needed to map the hidden frames")
        check_poses(sequence)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = scored_frames(len(sequence), config.stride, config.max_frames)
    results: dict[str, HideModeResult] = {}
    for mode in config.modes:
        hidden = HiddenSequence(sequence, mode, config.seed, config.hide)
        mode_dir = out_dir / safe_name(mode.name)
        if progress:
            print(f"hide mode {mode.name}: checking the masks ...", flush=True)
        stats = hidden_statistics(hidden, frames, config.min_hidden_pixels)
        if progress:
            print(f"  {stats['hidden_pixels']} of {stats['measured_pixels']} measured pixels hidden "
                  f"({100 * stats['hidden_share']:.1f} %) in {stats['frames']} frames", flush=True)
        # 1. Completion scores.
        fp = {"part": "completion", "sequence": str(hidden.name), "location": str(sequence.location),
              "frames": len(sequence), "scored": frames,
              "mode": to_plain(mode), "hide": to_plain(config.hide), "seed": config.seed,
              "depth_bins": list(config.depth_bins), "max_pixels": config.max_pixels,
              "histogram_limit_m": config.histogram_limit_m,
              "methods": {name: src.description for name, src in methods.items()}}
        done = _read_part(mode_dir / COMPLETION_FILE, fp) if resume else None
        if done is not None:
            completion = _scores_from_json(done["completion"])
        elif methods:
            completion = score_completion(hidden, methods, config, progress)
            _write_part(mode_dir / COMPLETION_FILE, fp,
                        {"completion": {n: s.to_json() for n, s in completion.items()}})
        else:
            completion = {}
        entry = HideModeResult(mode={"name": mode.name, "kind": mode.kind, "range_m": mode.range_m,
                                     "range_holes": mode.is_range},
                               hidden=stats, completion=completion)
        # 2. Maps.
        if mode in mapped:
            map_dir = mode_dir / MAP_DIR
            fp_map = {"part": "map", "sequence": str(hidden.name), "location": str(sequence.location),
                      "frames": len(sequence),
                      "mode": to_plain(mode), "hide": to_plain(config.hide), "seed": config.seed,
                      "map": to_plain(map_config), "evaluation": to_plain(config.evaluation),
                      "completion": map_completion.description if map_completion is not None else None}
            done = _read_part(mode_dir / MAP_SCORES_FILE, fp_map) if resume else None
            if done is None:
                if progress:
                    print(f"hide mode {mode.name}: mapping the reference (full raw depth) and "
                          f"{', '.join(config.evaluation.strategies)} (hidden depth) ...", flush=True)
                run = evaluate(hidden, map_config, map_dir, completion=map_completion, config=config.evaluation,
                               scene_mesh=None, resume=resume, progress=progress)
                strategies, reference = map_scores(run, map_dir, config.evaluation)
                done = {"strategies": {n: s.to_json() for n, s in strategies.items()},
                        "reference": to_plain(reference), "sections": run.sections}
                _write_part(mode_dir / MAP_SCORES_FILE, fp_map, done)
            entry.strategies = {n: RealStrategyScores(**s) for n, s in done["strategies"].items()}
            entry.reference = RealReferenceScores(**done["reference"])
            entry.sections = done.get("sections")
            entry.map_dir = str(map_dir.relative_to(out_dir))
        results[mode.name] = entry
    result = RealEvaluationResult(
        modes=results, primary_mode=config.modes[0].name, map_mode=mapped[0].name if mapped else None,
        frames=len(sequence), sequence=str(sequence.name), definitions=dict(DEFINITIONS),
        settings={"real": to_plain(config), "map": to_plain(map_config) if map_config is not None else None,
                  "methods": {name: src.description for name, src in methods.items()},
                  "map_completion": map_completion.description if map_completion is not None else None,
                  "scored_frames": frames},
        elapsed_s=time.perf_counter() - t0)
    atomic_write_text(out_dir / "results.json", json.dumps(result.to_json(), indent=1))
    return result
