"""The paper's evaluation protocol (DESIGN.md §3.7) and real-data free-space discovery.

:func:`evaluate` (synthetic sequences with ground truth) builds, in lock-step over the
frames, the reference map from the ground-truth depth and one map per fusion strategy,
all with the same poses and map parameters. Every ``curve_every`` frames it measures each
strategy's correct and incorrect free space against the reference *at the same frame*;
at the end it adds mesh accuracy (reference mesh -> strategy mesh) and, when the true
scene mesh is known, the distance of each strategy's mesh to it.

:func:`discover` (real data, no ground truth) reports the free space each strategy has
discovered at 25/50/75/100 % of the sequence (the paper's Table II).

Both run the same skeleton (:func:`_map_and_measure`): a checkpointed, resumable
mapper that measures one curve row every ``curve_every`` frames and saves
cross-sections of every map at a chosen frame; then they write their maps, meshes and
``results.json`` (an :class:`~pdcmap.evaluation.results.EvaluationResult` or
:class:`~pdcmap.evaluation.results.DiscoverResult`) and remove the checkpoint.
:mod:`pdcmap.evaluation.report` turns the output folder into a report.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pdcmap.completion.sources import CompletionSource
from pdcmap.data.frame import Frame, Sequence
from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.compare import FREE_PROB_EVALUATED, FREE_PROB_REFERENCE, FreeSpaceTracker, prob_to_log_odds
from pdcmap.evaluation.fusion import STRATEGIES, FusionConfig, map_config_for_fusion, parse_strategies
from pdcmap.evaluation.mesh_accuracy import as_mesh, mean_distance_to_mesh, read_mesh, sample_surface
from pdcmap.evaluation.outputs import safe_name, save_sections, write_curves_csv, write_mesh, write_records_csv
from pdcmap.evaluation.results import (
    DiscoverCurves,
    DiscoveredFreeSpace,
    DiscoverResult,
    EvaluationCurves,
    EvaluationResult,
    ReferenceScores,
    StrategyScores,
)
from pdcmap.evaluation.runner import GROUND_TRUTH, MapperResult, SequenceMapper
from pdcmap.io_utils import atomic_write_text, to_plain
from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping.mesh import merge_mesh_pieces, mesh_pieces

MAPS_DIR = "maps"
DISCOVER_PERCENTS = (25, 50, 75, 100)
_AXES = {"x": 0, "y": 1, "z": 2}

MapFactory = Callable[[], OccupancyMap]
MapLoader = Callable[[Path], OccupancyMap]


@dataclass
class EvaluationConfig:
    """Settings of :func:`evaluate` and :func:`discover`.

    Attributes
    ----------
    strategies : list of str
        Fusion strategies to map with (:data:`pdcmap.evaluation.fusion.STRATEGIES`).
    curve_every : int
        Measure the free-space curves every this many frames (and at the last frame).
        Default 1: the volumes are kept up to date as the maps change
        (:class:`~pdcmap.evaluation.compare.FreeSpaceTracker`), so a point costs a few
        % of a frame's mapping.
    save_every : int
        Checkpoint all maps every this many frames (0 = only at the end).
    mesh_samples : int
        Points sampled on the reference mesh for mesh accuracy.
    seed : int
        Seed of the mesh sampling.
    section_axis : str
        Axis normal to the cross-sections (``"x"``, ``"y"`` or ``"z"``).
    section_value : float or None
        Position (m, world) of the cross-sections along ``section_axis``; None = the
        mean camera position along that axis.
    section_frame : int or None
        Frame (0-based) after which cross-sections are taken; None = the last frame.
    evaluated_free_prob, reference_free_prob : float
        Free-space probability thresholds (DESIGN §3.7).
    fusion : FusionConfig
    """

    strategies: list[str] = field(default_factory=lambda: list(STRATEGIES))
    curve_every: int = 1
    save_every: int = 50
    mesh_samples: int = 100_000
    seed: int = 0
    section_axis: str = "z"
    section_value: float | None = None
    section_frame: int | None = None
    evaluated_free_prob: float = FREE_PROB_EVALUATED
    reference_free_prob: float = FREE_PROB_REFERENCE
    fusion: FusionConfig = field(default_factory=FusionConfig)

    def __post_init__(self) -> None:
        self.strategies = parse_strategies(self.strategies)
        if self.curve_every < 1:
            raise ConfigError(f"curve_every must be >= 1, got {self.curve_every}")
        if self.section_axis not in _AXES:
            raise ConfigError(f"section_axis must be x, y or z, got {self.section_axis!r}")
        prob_to_log_odds(self.evaluated_free_prob)
        prob_to_log_odds(self.reference_free_prob)


def _curve_frames(n: int, every: int, extra: tuple[int, ...] = ()) -> set[int]:
    frames = {i for i in range(n) if (i + 1) % every == 0}
    frames.add(n - 1)
    frames.update(i for i in extra if 0 <= i < n)
    return frames


def _section_value(sequence: Sequence, axis: str, value: float | None) -> float:
    if value is not None:
        return float(value)
    poses = np.asarray(sequence.poses, dtype=np.float64)
    if poses.size == 0 or not np.all(np.isfinite(poses[:, :3, 3])):
        raise DataError(sequence.name, "cannot place the cross-section: poses missing")
    return float(poses[:, _AXES[axis], 3].mean())


def _mesh_of(m: OccupancyMap) -> tuple[np.ndarray, np.ndarray]:
    return as_mesh(m.mesh())


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _check_not_empty(sequence: Sequence, out_dir: str | Path) -> Path:
    """``out_dir`` (created) if ``sequence`` has frames, else a DataError."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if len(sequence) == 0:
        raise DataError(sequence.name, "the sequence has no frames")
    return out_dir


def _map_and_measure(sequence: Sequence, tracks: list[str], map_config: MapConfig, out_dir: Path,
                     completion: CompletionSource | None, config: EvaluationConfig, *,
                     protocol: str, settings: dict[str, Any],
                     measure: Callable[[dict[str, OccupancyMap]], dict[str, Any]], section_tracks: list[str],
                     volume_every: int, extra_curve_frames: tuple[int, ...] = (),
                     resume: bool, progress: bool, map_factory: MapFactory | None,
                     map_loader: MapLoader | None) -> tuple[SequenceMapper, MapperResult]:
    """The run both protocols share: map ``tracks`` with checkpoints and resume.

    Every ``config.curve_every`` frames (and at the last frame and
    ``extra_curve_frames``) the row ``{"frame": i, **measure(maps)}`` is appended to
    ``extra["curve"]``; after frame ``config.section_frame`` the cross-sections of
    ``section_tracks`` go to ``out_dir/sections/`` and their index to
    ``extra["sections"]``. The checkpoints are marked with ``protocol`` and its
    ``settings``, so that a resume never mixes runs made with other settings.
    """
    n = len(sequence)
    section_frame = n - 1 if config.section_frame is None else int(config.section_frame)
    if not 0 <= section_frame < n:
        raise ConfigError(f"section frame {section_frame} is outside the sequence (0..{n - 1})")
    section_value = _section_value(sequence, config.section_axis, config.section_value)
    curve_at = _curve_frames(n, config.curve_every, extra_curve_frames)

    def on_step(i: int, frame: Frame, maps: dict[str, OccupancyMap], extra: dict[str, Any]) -> None:
        if i in curve_at:
            extra.setdefault("curve", []).append({"frame": i, **measure(maps)})
        if i == section_frame:
            extra["sections"] = save_sections({t: maps[t] for t in section_tracks}, out_dir,
                                              config.section_axis, section_value, i)

    mapper = SequenceMapper(sequence, tracks, map_config, out_dir, completion=completion, fusion=config.fusion,
                            save_every=config.save_every, volume_every=volume_every,
                            free_prob=config.evaluated_free_prob, progress=progress,
                            on_step=on_step, map_factory=map_factory, map_loader=map_loader,
                            fingerprint={"protocol": protocol, "curve_every": config.curve_every,
                                         "section": [config.section_axis, section_value, section_frame],
                                         **settings})
    return mapper, mapper.run(resume=resume)


def _settings(map_config: MapConfig, config: EvaluationConfig, completion: CompletionSource | None,
              **more: Any) -> dict[str, Any]:
    """The ``settings`` entry of ``results.json``."""
    return {"map": to_plain(map_config), "evaluation": to_plain(config),
            "completion": completion.description if completion is not None else None, **more}


def _write_results(out_dir: Path, results: EvaluationResult | DiscoverResult) -> None:
    atomic_write_text(out_dir / "results.json", json.dumps(results.to_json(), indent=1))


def evaluate(sequence: Sequence, map_config: MapConfig, out_dir: str | Path,
             completion: CompletionSource | None = None, config: EvaluationConfig | None = None,
             scene_mesh: str | Path | tuple[np.ndarray, np.ndarray] | None = None, resume: bool = False,
             progress: bool = True, map_factory: MapFactory | None = None,
             map_loader: MapLoader | None = None) -> EvaluationResult:
    """Run the protocol on a sequence with ground-truth depth; write ``results.json``.

    Parameters
    ----------
    sequence : pdcmap.data.Sequence
        Frames must carry ``depth_gt``.
    map_config : pdcmap.mapping.MapConfig
        Grid and sensor model shared by the reference and every strategy.
    out_dir : str or Path
        Output folder: ``results.json``, ``curves.csv``, ``frames.csv``, ``maps/``,
        ``sections/`` and ``checkpoint/``.
    completion : CompletionSource, optional
        Needed by ``C``, ``RC-quadratic`` and ``RC``.
    config : EvaluationConfig, optional
    scene_mesh : path or (vertices, faces), optional
        The true scene mesh (``scene.ply`` of a synthetic sequence).
    resume : bool
        Continue an interrupted evaluation from its last checkpoint.

    Returns
    -------
    EvaluationResult
        Per strategy ``correct_free_m3``, ``incorrect_free_m3``, ``mesh_accuracy_m``,
        ``scene_mesh_accuracy_m``, ...; the reference map's numbers, the curves and the
        settings (also in ``out_dir/results.json``).
    """
    config = config or EvaluationConfig()
    map_config = map_config_for_fusion(map_config, config.fusion)  # the free-only cap of the fusion rule
    out_dir = _check_not_empty(sequence, out_dir)
    n = len(sequence)
    first = sequence[0]
    if first.depth_gt is None:
        raise DataError(sequence.location,
                        "has no ground-truth depth (depth_gt): `pdcmap evaluate` needs a synthetic "
                        "sequence; use `pdcmap discover` for real data")
    strategies = list(config.strategies)
    trackers: dict[str, FreeSpaceTracker] = {}

    def measure(maps: dict[str, OccupancyMap]) -> dict[str, Any]:
        ref = maps[GROUND_TRUTH]
        row: dict[str, Any] = {"reference_free_m3": ref.free_volume(config.reference_free_prob)}
        for name in strategies:
            tracker = trackers.get(name)
            if tracker is None or tracker.evaluated is not maps[name] or tracker.reference is not ref:
                tracker = trackers[name] = FreeSpaceTracker(maps[name], ref, config.evaluated_free_prob,
                                                            config.reference_free_prob)
            cmp = tracker.comparison()
            row[name] = {"correct_free_m3": cmp.correct_free_m3, "incorrect_free_m3": cmp.incorrect_free_m3}
        return row

    mapper, run = _map_and_measure(
        sequence, [GROUND_TRUTH] + strategies, map_config, out_dir, completion, config,
        protocol="evaluate", settings={"thresholds": [config.evaluated_free_prob, config.reference_free_prob]},
        measure=measure, section_tracks=[GROUND_TRUTH] + strategies, volume_every=0,
        resume=resume, progress=progress, map_factory=map_factory, map_loader=map_loader)
    maps = run.maps
    curve = run.extra.get("curve", [])
    final = curve[-1]

    # Meshes and accuracies.
    if progress:
        print("meshing and measuring mesh accuracy ...", flush=True)
    ref_mesh = _mesh_of(maps[GROUND_TRUTH])
    scene = None
    if scene_mesh is not None:
        scene = read_mesh(scene_mesh) if isinstance(scene_mesh, (str, Path)) else as_mesh(scene_mesh)

    samples: dict[str, np.ndarray] = {}  # points on each mesh, sampled once (same seed, same points)

    def accuracy(source_name: str, source: tuple[np.ndarray, np.ndarray],
                 target: tuple[np.ndarray, np.ndarray] | None) -> float | None:
        if target is None:
            return None
        if source_name not in samples:
            samples[source_name] = sample_surface(*source, config.mesh_samples, config.seed)
        return _finite_or_none(mean_distance_to_mesh(samples[source_name], target))

    maps_dir = out_dir / MAPS_DIR
    maps_dir.mkdir(exist_ok=True)
    write_mesh(maps_dir / "reference.ply", ref_mesh)
    scores: dict[str, StrategyScores] = {}
    for name in strategies:
        maps[name].save(maps_dir / f"{safe_name(name)}.pdcmap")  # before its mesh exists: peaks apart
        free_m3 = maps[name].free_volume(config.evaluated_free_prob)
        occupied_m3 = float(maps[name].occupied_volume())
        pieces = mesh_pieces(maps[name])
        # Saved, measured and cut into mesh pieces: let its map and tracker go before
        # the pieces are merged and the distance queries build their search structure
        # (at 0.0146 m the maps of the R+C baselines and their meshes hold most of the
        # memory).
        del maps[name]
        trackers.pop(name, None)
        mesh = as_mesh(merge_mesh_pieces(pieces))
        del pieces
        write_mesh(maps_dir / f"{safe_name(name)}.ply", mesh)
        correct, incorrect = final[name]["correct_free_m3"], final[name]["incorrect_free_m3"]
        scores[name] = StrategyScores(
            correct_free_m3=correct,
            incorrect_free_m3=incorrect,
            mesh_accuracy_m=accuracy(GROUND_TRUTH, ref_mesh, mesh),
            # The other direction (points on this map's mesh to the reference mesh):
            # penalises wrong surfaces but not missing ones.
            mesh_accuracy_eval_to_ref_m=accuracy(name, mesh, ref_mesh),
            scene_mesh_accuracy_m=accuracy(name, mesh, scene),
            free_m3=free_m3,
            occupied_m3=occupied_m3,
            mesh_faces=int(len(mesh[1])),
            incorrect_share=incorrect / correct if correct > 0 else None,
        )
        del mesh
        samples.pop(name, None)
    maps[GROUND_TRUTH].save(maps_dir / "reference.pdcmap")
    reference = ReferenceScores(free_m3=final["reference_free_m3"],
                                occupied_m3=float(maps[GROUND_TRUTH].occupied_volume()),
                                scene_mesh_accuracy_m=accuracy(GROUND_TRUTH, ref_mesh, scene),
                                mesh_faces=int(len(ref_mesh[1])))
    if "R" in scores and scores["R"].correct_free_m3 > 0:
        r = scores["R"].correct_free_m3
        for entry in scores.values():
            entry.correct_vs_R = entry.correct_free_m3 / r
    curves = EvaluationCurves(
        frames=[row["frame"] for row in curve],
        reference_free_m3=[row["reference_free_m3"] for row in curve],
        correct_free_m3={name: [row[name]["correct_free_m3"] for row in curve] for name in strategies},
        incorrect_free_m3={name: [row[name]["incorrect_free_m3"] for row in curve] for name in strategies},
    )
    settings = _settings(
        map_config, config, completion,
        thresholds={"evaluated_free_prob": config.evaluated_free_prob,
                    "evaluated_free_log_odds": prob_to_log_odds(config.evaluated_free_prob),
                    "reference_free_prob": config.reference_free_prob,
                    "reference_free_log_odds": prob_to_log_odds(config.reference_free_prob)},
        mesh_accuracy="mesh_accuracy_m: mean distance from points sampled on the reference map's "
                      "mesh to the strategy's mesh (DESIGN 3.7); mesh_accuracy_eval_to_ref_m: from "
                      "the strategy's mesh to the reference mesh; scene_mesh_accuracy_m: from the "
                      "strategy's mesh to the true scene mesh")
    results = EvaluationResult(strategies=scores, frames=n, reference=reference, curves=curves,
                               sections=run.extra.get("sections"), sequence=str(sequence.name),
                               settings=settings, elapsed_s=run.elapsed_s)
    _write_results(out_dir, results)
    write_curves_csv(out_dir / "curves.csv", curves)
    mapper.discard_checkpoint()  # the final maps are in maps/
    return results


def discover_frames(n: int, percents: tuple[int, ...] = DISCOVER_PERCENTS) -> dict[str, int]:
    """0-based frame index after which ``p`` % of an ``n``-frame sequence is integrated."""
    return {str(p): max(int(math.ceil(p / 100.0 * n)), 1) - 1 for p in percents}


def discover(sequence: Sequence, map_config: MapConfig, out_dir: str | Path,
             completion: CompletionSource | None = None, config: EvaluationConfig | None = None,
             resume: bool = False, progress: bool = True,
             map_factory: MapFactory | None = None,
             map_loader: MapLoader | None = None) -> DiscoverResult:
    """Free space discovered by each strategy at 25/50/75/100 % of a sequence.

    Returns
    -------
    DiscoverResult
        Per strategy ``free_m3_at`` (``"25"``, ``"50"``, ``"75"``, ``"100"``), the
        curves and the settings; also written to ``out_dir/results.json``.
    """
    config = config or EvaluationConfig(strategies=["R", "RC"])
    map_config = map_config_for_fusion(map_config, config.fusion)  # the free-only cap of the fusion rule
    out_dir = _check_not_empty(sequence, out_dir)
    n = len(sequence)
    at = discover_frames(n)
    strategies = list(config.strategies)

    def measure(maps: dict[str, OccupancyMap]) -> dict[str, Any]:
        return {name: maps[name].free_volume(config.evaluated_free_prob) for name in strategies}

    mapper, run = _map_and_measure(
        sequence, strategies, map_config, out_dir, completion, config,
        protocol="discover", settings={"threshold": config.evaluated_free_prob},
        measure=measure, section_tracks=strategies, volume_every=1,
        extra_curve_frames=tuple(at.values()),
        resume=resume, progress=progress, map_factory=map_factory, map_loader=map_loader)
    curve = run.extra.get("curve", [])
    by_frame = {row["frame"]: row for row in curve}
    maps_dir = out_dir / MAPS_DIR
    maps_dir.mkdir(exist_ok=True)
    found: dict[str, DiscoveredFreeSpace] = {}
    for name in strategies:
        found[name] = DiscoveredFreeSpace(free_m3_at={p: by_frame[i][name] for p, i in at.items()},
                                          occupied_m3=float(run.maps[name].occupied_volume()))
        run.maps[name].save(maps_dir / f"{safe_name(name)}.pdcmap")
        write_mesh(maps_dir / f"{safe_name(name)}.ply", _mesh_of(run.maps[name]))
    if "R" in found:
        r_at = found["R"].free_m3_at
        for entry in found.values():
            entry.ratio_vs_R_at = {p: (v / r_at[p] if r_at[p] > 0 else None) for p, v in entry.free_m3_at.items()}
    curves = DiscoverCurves(frames=[row["frame"] for row in curve],
                            free_m3={name: [row[name] for row in curve] for name in strategies})
    results = DiscoverResult(strategies=found, frames=n, frames_at=at, curves=curves,
                             sections=run.extra.get("sections"), sequence=str(sequence.name),
                             settings=_settings(map_config, config, completion,
                                                free_prob=config.evaluated_free_prob),
                             elapsed_s=run.elapsed_s)
    _write_results(out_dir, results)
    write_records_csv(out_dir / "frames.csv", run.records)
    mapper.discard_checkpoint()  # the final maps are in maps/
    return results
