"""The paper's evaluation protocol (DESIGN.md §3.7) and real-data free-space discovery.

:func:`evaluate` (synthetic sequences with ground truth) builds, in lock-step over the
frames, the reference map from the ground-truth depth and one map per fusion strategy,
all with the same poses and map parameters. Every ``curve_every`` frames it measures each
strategy's correct and incorrect free space against the reference *at the same frame*;
at the end it adds mesh accuracy (reference mesh -> strategy mesh) and, when the true
scene mesh is known, the distance of each strategy's mesh to it.

:func:`discover` (real data, no ground truth) reports the free space each strategy has
discovered at 25/50/75/100 % of the sequence (the paper's Table II).

Both save cross-sections of every map at a chosen frame and write ``results.json``;
:mod:`pdcmap.evaluation.report` turns the output folder into a report.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.compare import (
    FREE_PROB_EVALUATED,
    FREE_PROB_REFERENCE,
    compare_free_space,
    free_volume_m3,
    prob_to_log_odds,
    reference_intervals,
)
from pdcmap.evaluation.fusion import STRATEGIES, FusionConfig, parse_strategies
from pdcmap.evaluation.mesh_accuracy import as_mesh, mesh_accuracy, read_mesh
from pdcmap.evaluation.runner import (
    GROUND_TRUTH,
    CompletionSource,
    SequenceMapper,
    _plain,
    write_records_csv,
)
from pdcmap.io_utils import atomic_write_bytes, atomic_write_text

SECTIONS_DIR = "sections"
MAPS_DIR = "maps"
DISCOVER_PERCENTS = (25, 50, 75, 100)
_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass
class EvaluationConfig:
    """Settings of :func:`evaluate` and :func:`discover`.

    Attributes
    ----------
    strategies : list of str
        Fusion strategies to map with (:data:`pdcmap.evaluation.fusion.STRATEGIES`).
    curve_every : int
        Measure the free-space curves every this many frames (and at the last frame).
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
    curve_every: int = 10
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


def _section_value(sequence: Any, axis: str, value: float | None) -> float:
    if value is not None:
        return float(value)
    poses = np.asarray(sequence.poses, dtype=np.float64)
    if poses.size == 0 or not np.all(np.isfinite(poses[:, :3, 3])):
        raise DataError(getattr(sequence, "name", None), "cannot place the cross-section: poses missing")
    return float(poses[:, _AXES[axis], 3].mean())


def save_sections(maps: dict[str, Any], out_dir: Path, axis: str, value: float, frame: int) -> dict:
    """Cross-sections of every map as ``out_dir/sections/<name>.png`` plus an index.

    Returns the index: ``{"axis", "value", "frame", "images": {name: {"file", "extent"}}}``.
    """
    from PIL import Image

    from pdcmap.mapping.cross_section import cross_section

    sec_dir = out_dir / SECTIONS_DIR
    sec_dir.mkdir(parents=True, exist_ok=True)
    index = {"axis": axis, "value": value, "frame": int(frame), "images": {}}
    extent = common_extent(maps.values(), axis)
    for name, m in maps.items():
        rgb, extent = cross_section(m, axis, value, extent=extent)
        fname = f"{_safe(name)}.png"
        import io as _io

        buf = _io.BytesIO()
        Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(buf, format="PNG")
        atomic_write_bytes(sec_dir / fname, buf.getvalue())
        index["images"][name] = {"file": f"{SECTIONS_DIR}/{fname}",
                                 "extent": [float(v) for v in np.asarray(extent).ravel()]}
    atomic_write_text(sec_dir / "index.json", json.dumps(index, indent=1))
    return index


def common_extent(maps: Any, axis: str) -> tuple[float, float, float, float] | None:
    """In-plane box (u_min, u_max, v_min, v_max) (m) of the observed space of all maps,
    so that side-by-side cross-sections share their axes; None if nothing is observed."""
    u, v = {"x": (1, 2), "y": (0, 2), "z": (0, 1)}[axis]
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for m in maps:
        leaves = m.leaves()
        seen = np.asarray(leaves.observed, dtype=bool)
        if not seen.any():
            continue
        corner = np.asarray(leaves.coords, dtype=np.int64)[seen]
        size = np.asarray(leaves.size, dtype=np.int64)[seen]
        origin = np.asarray(m.origin, dtype=np.float64)
        lo = np.minimum(lo, origin + corner.min(axis=0) * m.voxel_size)
        hi = np.maximum(hi, origin + (corner + size[:, None]).max(axis=0) * m.voxel_size)
    if not np.all(np.isfinite(lo)):
        return None
    return (float(lo[u]), float(hi[u]), float(lo[v]), float(hi[v]))


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _mesh_of(m: Any) -> tuple[np.ndarray, np.ndarray]:
    return as_mesh(m.mesh())


def _finite_or_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def evaluate(sequence: Any, map_config: Any, out_dir: str | Path,
             completion: CompletionSource | None = None, config: EvaluationConfig | None = None,
             scene_mesh: str | Path | tuple | None = None, resume: bool = False,
             progress: bool = True, map_factory: Callable[[], Any] | None = None,
             map_loader: Callable[[Path], Any] | None = None) -> dict:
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
    dict
        ``{"strategies": {name: {"correct_free_m3", "incorrect_free_m3",
        "mesh_accuracy_m", "scene_mesh_accuracy_m", ...}}, "frames": N,
        "reference": {...}, "curves": {...}, "settings": {...}}``.
    """
    config = config or EvaluationConfig()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = len(sequence)
    if n == 0:
        raise DataError(getattr(sequence, "name", None), "the sequence has no frames")
    first = sequence[0]
    if first.depth_gt is None:
        raise DataError(getattr(sequence, "path", getattr(sequence, "name", None)),
                        "has no ground-truth depth (depth_gt): `pdcmap evaluate` needs a synthetic "
                        "sequence; use `pdcmap discover` for real data")
    section_frame = n - 1 if config.section_frame is None else int(config.section_frame)
    if not 0 <= section_frame < n:
        raise ConfigError(f"section frame {section_frame} is outside the sequence (0..{n - 1})")
    section_value = _section_value(sequence, config.section_axis, config.section_value)
    curve_at = _curve_frames(n, config.curve_every)
    strategies = list(config.strategies)

    def on_step(i: int, frame: Any, maps: dict, extra: dict) -> None:
        if i in curve_at:
            ref = reference_intervals(maps[GROUND_TRUTH], config.reference_free_prob)
            row = {"frame": i, "reference_free_m3": ref.volume_m3}
            for name in strategies:
                cmp = compare_free_space(maps[name], ref, evaluated_prob=config.evaluated_free_prob,
                                         voxel_size=float(maps[name].voxel_size))
                row[name] = {"correct_free_m3": cmp.correct_free_m3,
                             "incorrect_free_m3": cmp.incorrect_free_m3}
            extra.setdefault("curve", []).append(row)
        if i == section_frame:
            extra["sections"] = save_sections({GROUND_TRUTH: maps[GROUND_TRUTH],
                                               **{s: maps[s] for s in strategies}},
                                              out_dir, config.section_axis, section_value, i)

    mapper = SequenceMapper(sequence, [GROUND_TRUTH] + strategies, map_config, out_dir,
                            completion=completion, fusion=config.fusion, save_every=config.save_every,
                            volume_every=0, progress=progress, on_step=on_step,
                            map_factory=map_factory, map_loader=map_loader,
                            fingerprint={"protocol": "evaluate", "curve_every": config.curve_every,
                                         "section": [config.section_axis, section_value, section_frame],
                                         "thresholds": [config.evaluated_free_prob,
                                                        config.reference_free_prob]})
    run = mapper.run(resume=resume)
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
    maps_dir = out_dir / MAPS_DIR
    maps_dir.mkdir(exist_ok=True)
    _write_mesh(maps_dir / "reference.ply", ref_mesh)
    results: dict[str, Any] = {"strategies": {}, "frames": n}
    for name in strategies:
        mesh = _mesh_of(maps[name])
        _write_mesh(maps_dir / f"{_safe(name)}.ply", mesh)
        maps[name].save(maps_dir / f"{_safe(name)}.pdcmap")
        entry = {
            "correct_free_m3": final[name]["correct_free_m3"],
            "incorrect_free_m3": final[name]["incorrect_free_m3"],
            "mesh_accuracy_m": _finite_or_none(mesh_accuracy(ref_mesh, mesh, config.mesh_samples, config.seed)),
            # The other direction (points on this map's mesh to the reference mesh):
            # penalises wrong surfaces but not missing ones.
            "mesh_accuracy_eval_to_ref_m": _finite_or_none(
                mesh_accuracy(mesh, ref_mesh, config.mesh_samples, config.seed)),
            "scene_mesh_accuracy_m": (_finite_or_none(mesh_accuracy(mesh, scene, config.mesh_samples, config.seed))
                                      if scene is not None else None),
            "free_m3": free_volume_m3(maps[name], config.evaluated_free_prob),
            "occupied_m3": float(maps[name].occupied_volume()),
            "mesh_faces": int(len(mesh[1])),
        }
        entry["incorrect_share"] = (entry["incorrect_free_m3"] / entry["correct_free_m3"]
                                    if entry["correct_free_m3"] > 0 else None)
        results["strategies"][name] = entry
    maps[GROUND_TRUTH].save(maps_dir / "reference.pdcmap")
    results["reference"] = {
        "free_m3": final["reference_free_m3"],
        "occupied_m3": float(maps[GROUND_TRUTH].occupied_volume()),
        "scene_mesh_accuracy_m": (_finite_or_none(mesh_accuracy(ref_mesh, scene, config.mesh_samples, config.seed))
                                  if scene is not None else None),
        "mesh_faces": int(len(ref_mesh[1])),
    }
    if "R" in results["strategies"] and results["strategies"]["R"]["correct_free_m3"] > 0:
        r = results["strategies"]["R"]["correct_free_m3"]
        for entry in results["strategies"].values():
            entry["correct_vs_R"] = entry["correct_free_m3"] / r
    results["curves"] = {
        "frames": [row["frame"] for row in curve],
        "reference_free_m3": [row["reference_free_m3"] for row in curve],
        **{name: {"correct_free_m3": [row[name]["correct_free_m3"] for row in curve],
                  "incorrect_free_m3": [row[name]["incorrect_free_m3"] for row in curve]}
           for name in strategies},
    }
    results["sections"] = run.extra.get("sections")
    results["sequence"] = str(getattr(sequence, "name", ""))
    results["settings"] = {
        "map": _plain(map_config),
        "evaluation": _plain(config),
        "completion": completion.description if completion is not None else None,
        "thresholds": {"evaluated_free_prob": config.evaluated_free_prob,
                       "evaluated_free_log_odds": prob_to_log_odds(config.evaluated_free_prob),
                       "reference_free_prob": config.reference_free_prob,
                       "reference_free_log_odds": prob_to_log_odds(config.reference_free_prob)},
        "mesh_accuracy": "mesh_accuracy_m: mean distance from points sampled on the reference map's "
                         "mesh to the strategy's mesh (DESIGN 3.7); mesh_accuracy_eval_to_ref_m: from "
                         "the strategy's mesh to the reference mesh; scene_mesh_accuracy_m: from the "
                         "strategy's mesh to the true scene mesh",
    }
    results["elapsed_s"] = run.elapsed_s
    atomic_write_text(out_dir / "results.json", json.dumps(_plain(results), indent=1))
    _write_curves_csv(out_dir / "curves.csv", results["curves"], strategies)
    mapper.discard_checkpoint()  # the final maps are in maps/
    return results


def _write_mesh(path: Path, mesh: tuple[np.ndarray, np.ndarray]) -> None:
    from pdcmap.mapping.mesh import write_ply

    write_ply(path, mesh[0], mesh[1])


def _write_curves_csv(path: Path, curves: dict, strategies: list[str]) -> None:
    cols = ["frame", "reference_free_m3"]
    for s in strategies:
        cols += [f"{s}_correct_free_m3", f"{s}_incorrect_free_m3"]
    lines = [",".join(cols)]
    for k, f in enumerate(curves["frames"]):
        vals = [str(f), f"{curves['reference_free_m3'][k]:.6f}"]
        for s in strategies:
            vals += [f"{curves[s]['correct_free_m3'][k]:.6f}", f"{curves[s]['incorrect_free_m3'][k]:.6f}"]
        lines.append(",".join(vals))
    atomic_write_text(path, "\n".join(lines) + "\n")


def discover_frames(n: int, percents: tuple[int, ...] = DISCOVER_PERCENTS) -> dict[str, int]:
    """0-based frame index after which ``p`` % of an ``n``-frame sequence is integrated."""
    return {str(p): max(int(math.ceil(p / 100.0 * n)), 1) - 1 for p in percents}


def discover(sequence: Any, map_config: Any, out_dir: str | Path,
             completion: CompletionSource | None = None, config: EvaluationConfig | None = None,
             resume: bool = False, progress: bool = True,
             map_factory: Callable[[], Any] | None = None,
             map_loader: Callable[[Path], Any] | None = None) -> dict:
    """Free space discovered by each strategy at 25/50/75/100 % of a sequence.

    Returns
    -------
    dict
        ``{"strategies": {name: {"free_m3_at": {"25", "50", "75", "100"}, ...}},
        "frames": N, "curves": {...}, ...}``; also written to ``out_dir/results.json``.
    """
    config = config or EvaluationConfig(strategies=["R", "RC"])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = len(sequence)
    if n == 0:
        raise DataError(getattr(sequence, "name", None), "the sequence has no frames")
    at = discover_frames(n)
    section_frame = n - 1 if config.section_frame is None else int(config.section_frame)
    if not 0 <= section_frame < n:
        raise ConfigError(f"section frame {section_frame} is outside the sequence (0..{n - 1})")
    section_value = _section_value(sequence, config.section_axis, config.section_value)
    curve_at = _curve_frames(n, config.curve_every, tuple(at.values()))
    strategies = list(config.strategies)

    def on_step(i: int, frame: Any, maps: dict, extra: dict) -> None:
        if i in curve_at:
            row = {"frame": i}
            for name in strategies:
                row[name] = free_volume_m3(maps[name], config.evaluated_free_prob)
            extra.setdefault("curve", []).append(row)
        if i == section_frame:
            extra["sections"] = save_sections({s: maps[s] for s in strategies}, out_dir,
                                              config.section_axis, section_value, i)

    mapper = SequenceMapper(sequence, strategies, map_config, out_dir, completion=completion,
                            fusion=config.fusion, save_every=config.save_every, volume_every=1,
                            progress=progress, on_step=on_step, map_factory=map_factory,
                            map_loader=map_loader,
                            fingerprint={"protocol": "discover", "curve_every": config.curve_every,
                                         "section": [config.section_axis, section_value, section_frame],
                                         "threshold": config.evaluated_free_prob})
    run = mapper.run(resume=resume)
    curve = run.extra.get("curve", [])
    by_frame = {row["frame"]: row for row in curve}
    maps_dir = out_dir / MAPS_DIR
    maps_dir.mkdir(exist_ok=True)
    results: dict[str, Any] = {"strategies": {}, "frames": n, "frames_at": at}
    for name in strategies:
        results["strategies"][name] = {
            "free_m3_at": {p: by_frame[i][name] for p, i in at.items()},
            "occupied_m3": float(run.maps[name].occupied_volume()),
        }
        run.maps[name].save(maps_dir / f"{_safe(name)}.pdcmap")
        _write_mesh(maps_dir / f"{_safe(name)}.ply", _mesh_of(run.maps[name]))
    if "R" in results["strategies"]:
        r_at = results["strategies"]["R"]["free_m3_at"]
        for entry in results["strategies"].values():
            entry["ratio_vs_R_at"] = {p: (v / r_at[p] if r_at[p] > 0 else None)
                                      for p, v in entry["free_m3_at"].items()}
    results["curves"] = {"frames": [row["frame"] for row in curve],
                         **{name: {"free_m3": [row[name] for row in curve]} for name in strategies}}
    results["sections"] = run.extra.get("sections")
    results["sequence"] = str(getattr(sequence, "name", ""))
    results["settings"] = {"map": _plain(map_config), "evaluation": _plain(config),
                           "completion": completion.description if completion is not None else None,
                           "free_prob": config.evaluated_free_prob}
    results["elapsed_s"] = run.elapsed_s
    atomic_write_text(out_dir / "results.json", json.dumps(_plain(results), indent=1))
    write_records_csv(out_dir / "frames.csv", run.records)
    mapper.discard_checkpoint()  # the final maps are in maps/
    return results
