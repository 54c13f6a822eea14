"""The end-to-end demo: synthesise, complete, map with every strategy, evaluate, report.

:func:`run_demo` is what ``pdcmap demo`` (and ``make demo``) runs. Each stage is skipped
when its output is already there (the sequence) or resumes (the completion), so a second
run costs only the evaluation.
"""

from __future__ import annotations

import inspect
import time
from pathlib import Path
from typing import Any, Callable

from pdcmap.completion.completed_io import complete_sequence
from pdcmap.completion.methods import load_method
from pdcmap.completion.sources import CompletedFolder, completion_beyond_range
from pdcmap.data.layout import read_layout
from pdcmap.data.synth import SynthConfig, write_synthetic_sequence
from pdcmap.evaluation.fusion import STRATEGIES
from pdcmap.evaluation.map_setup import build_map_config
from pdcmap.evaluation.protocol import EvaluationConfig, evaluate
from pdcmap.evaluation.report import write_report


def _sequence_ready(path: Path, n_frames: int, size: tuple[int, int]) -> bool:
    if not (path / "depth.txt").is_file() or not (path / "scene.ply").is_file():
        return False
    try:
        seq = read_layout(path)
    except Exception:  # an unreadable leftover: regenerate
        return False
    return len(seq) == n_frames and seq.intrinsics.shape == (size[1], size[0]) and seq.has_ground_truth


def run_demo(out_dir: Path, family: str = "hall", seed: int = 7, n_frames: int = 240,
             size: tuple[int, int] = (320, 240), voxel_size: float = 0.03,
             checkpoint: Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Run the demo into ``out_dir``; returns ``{"results", "report", "timings"}``.

    Layout: ``out_dir/sequence`` (the synthetic pdcmap layout), ``out_dir/completion``
    (``pdcmap complete`` output), and the evaluation and report in ``out_dir`` itself.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    seq_dir = out_dir / "sequence"
    t = time.perf_counter()
    if not _sequence_ready(seq_dir, n_frames, size):
        print(f"[1/4] generating a synthetic {family!r} sequence (seed {seed}, {n_frames} frames, "
              f"{size[0]}x{size[1]}) ...", flush=True)
        config = SynthConfig(width=size[0], height=size[1])
        write_synthetic_sequence(seq_dir, family, seed, n_frames, config, progress=progress,
                                 **({"overwrite": True} if _accepts_overwrite(write_synthetic_sequence) else {}))
    else:
        print(f"[1/4] reusing the synthetic sequence in {seq_dir}", flush=True)
    timings["synthesis_s"] = time.perf_counter() - t
    sequence = read_layout(seq_dir)

    t = time.perf_counter()
    print("[2/4] completing depth with "
          f"{'the shipped default model' if checkpoint is None else checkpoint} ...", flush=True)
    comp_dir = out_dir / "completion"
    method = load_method("network", checkpoint)
    # The range floor's classifier runs in the same pass and its probability is stored, so
    # that the maps read it from the folder.
    complete_sequence(sequence, method, comp_dir,
                      info={"method": "network", "checkpoint": str(checkpoint) if checkpoint else "default"},
                      batch_size=8, copy_source=False, progress=progress,
                      beyond_range=completion_beyond_range(method, "default", checkpoint))
    timings["completion_s"] = time.perf_counter() - t

    t = time.perf_counter()
    print(f"[3/4] mapping with the reference and {', '.join(STRATEGIES)} at {voxel_size} m ...", flush=True)
    map_config = build_map_config(sequence, preset="interiornet", voxel_size=voxel_size)
    config = EvaluationConfig(strategies=list(STRATEGIES), curve_every=1,
                              save_every=max(1, n_frames // 4), mesh_samples=50_000)
    results = evaluate(sequence, map_config, out_dir, completion=CompletedFolder(comp_dir), config=config,
                       scene_mesh=sequence.scene_mesh_path, progress=progress)
    timings["evaluation_s"] = time.perf_counter() - t

    print("[4/4] writing the report ...", flush=True)
    report = write_report(out_dir, results, title=f"pdcmap demo: synthetic {family} (seed {seed}), "
                                                  f"{n_frames} frames")
    return {"results": results, "report": report, "timings": timings}


def _accepts_overwrite(fn: Callable[..., Any]) -> bool:
    try:
        return "overwrite" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
