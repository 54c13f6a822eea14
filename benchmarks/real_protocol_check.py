"""Does ``evaluate-real`` (no ground truth) measure what ``evaluate`` (ground truth) measures?

On synthetic sequences, for every strategy and for RC under several free-only margins,
three numbers side by side:

- **true, full frames**: ``evaluate`` as a user runs it (raw frames, reference map from
  the ground-truth depth);
- **true, cut frames**: ``evaluate`` on the frames with everything beyond the range cut
  hidden (what the real-data protocol maps), reference from the ground truth;
- **real protocol**: ``evaluate_real`` with the same cut, ground truth ignored
  (reference from the full raw depth): correct, incorrect (the reference observed the
  space and did not find it free) and free space outside the reference.

The protocol is useful if it ranks the strategies as the truth does and if its
incorrect free space rises and falls with the true one. The network's completions are
computed once per frame and sequence variant and shared by all runs (the cut frames'
completions from the cut frames only). Usage::

    python benchmarks/real_protocol_check.py data/val/office data/val/hall --out out/val --frames 300
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.sources import CompletionSource, completion_method  # noqa: E402
from pdcmap.data.frame import Sequence  # noqa: E402
from pdcmap.data.hide import HiddenSequence, HideMode  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.evaluation.fusion import STRATEGIES, FusionConfig  # noqa: E402
from pdcmap.evaluation.map_setup import build_map_config  # noqa: E402
from pdcmap.evaluation.protocol import EvaluationConfig, evaluate  # noqa: E402
from pdcmap.evaluation.real import RealEvaluationConfig, evaluate_real, map_scores  # noqa: E402
from pdcmap.io_utils import atomic_write_text, write_figure_png  # noqa: E402


class SharedCompletion(CompletionSource):
    """A completion computed once per frame and depth image (keyed by index and a
    checksum of the depth it was given), so that several runs share it."""

    def __init__(self, source: CompletionSource, name: str):
        self.source = source
        self.description = f"{source.description} ({name}, shared)"
        self._cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def complete(self, index, frame):
        key = (int(index), zlib.crc32(np.ascontiguousarray(frame.depth).tobytes()))
        if key not in self._cache:
            self._cache[key] = self.source.complete(index, frame)
        return self._cache[key]


class CutWithTruth(Sequence):
    """The cut frames of a :class:`HiddenSequence` with the true ground truth put back."""

    def __init__(self, hidden: HiddenSequence):
        self.hidden = hidden
        self.name = f"{hidden.name}+gt"
        self.path = hidden.path

    @property
    def intrinsics(self):
        return self.hidden.intrinsics

    @property
    def has_ground_truth(self):
        return True

    @property
    def meta(self):  # type: ignore[override]
        return self.hidden.meta

    def __len__(self):
        return len(self.hidden)

    @property
    def poses(self):
        return self.hidden.poses

    def load(self, index):
        return replace(self.hidden.load(index), depth_gt=self.hidden.base.load(index).depth_gt)


def _scores(run, out: Path, config: EvaluationConfig) -> dict:
    strategies, _ = map_scores(run, out, config)
    return {name: s.to_json() for name, s in strategies.items()}


def check_scene(path: Path, out: Path, frames: int | None, voxel: float, cut: float, margins: list[float],
                seed: int) -> dict:
    seq = open_sequence(path)
    seq = seq.first(frames) if frames else seq
    map_config = build_map_config(seq, "interiornet", voxel_size=voxel)
    network = completion_method("network")
    full_completion = SharedCompletion(network, "full frames")
    cut_completion = SharedCompletion(network, "cut frames")
    mode = HideMode("range", cut)
    cut_truth = CutWithTruth(HiddenSequence(seq, mode, seed))
    rows = []
    for margin in margins:
        strategies = list(STRATEGIES) if margin == 1.0 else ["RC"]
        cfg = EvaluationConfig(strategies=strategies, curve_every=10 ** 6, save_every=0, mesh_samples=20_000,
                               fusion=FusionConfig(free_only_margin_sigmas=margin))
        t0 = time.perf_counter()
        sub = out / f"margin{margin:g}"
        full = evaluate(seq, map_config, sub / "true_full", completion=full_completion, config=cfg, progress=False)
        cut_run = evaluate(cut_truth, map_config, sub / "true_cut", completion=cut_completion, config=cfg,
                           progress=False)
        real = evaluate_real(seq, map_config, sub / "real", {}, map_completion=cut_completion,
                             config=RealEvaluationConfig(modes=[mode], seed=seed, evaluation=cfg), progress=False)
        rows.append({"margin": margin,
                     "true_full": _scores(full, sub / "true_full", cfg),
                     "true_cut": _scores(cut_run, sub / "true_cut", cfg),
                     "real": {n: s.to_json() for n, s in real.modes[mode.name].strategies.items()},
                     "reference_free_m3": {"true_full": full.reference.free_m3, "true_cut": cut_run.reference.free_m3,
                                           "real": real.modes[mode.name].reference.free_m3},
                     "seconds": time.perf_counter() - t0})
        print(f"{path.name} margin {margin:g}: {rows[-1]['seconds']:.0f} s", flush=True)
    return {"scene": path.name, "frames": len(seq), "voxel_size": voxel, "range_cut": cut, "rows": rows}


def _order(scores: dict, key: str, reverse: bool) -> list[str]:
    return sorted(scores, key=lambda n: scores[n][key], reverse=reverse)


def _true_incorrect(s: dict) -> float:
    """``evaluate``'s incorrect free space: not free in the ground-truth reference
    (occupied, uncertain or unknown there)."""
    return s["incorrect_free_m3"] + s["free_outside_reference_m3"]


def markdown(results: list[dict]) -> str:
    lines = []
    for r in results:
        base = next(row for row in r["rows"] if row["margin"] == 1.0)
        lines += [f"### {r['scene']} ({r['frames']} frames, {r['voxel_size'] * 100:g} cm voxels, cut at "
                  f"{r['range_cut']:g} m)", "",
                  "| strategy | true correct, full (m³) | true incorrect, full | true correct, cut | "
                  "true incorrect, cut | real correct | real incorrect | (occupied) | real outside ref. |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for name in base["real"]:
            tf, tc, re = base["true_full"][name], base["true_cut"][name], base["real"][name]
            lines.append(f"| {name} | {tf['correct_free_m3']:.2f} | {_true_incorrect(tf):.3f} | "
                         f"{tc['correct_free_m3']:.2f} | {_true_incorrect(tc):.3f} | {re['correct_free_m3']:.2f} | "
                         f"{re['incorrect_free_m3']:.3f} | {re['incorrect_occupied_m3']:.3f} | "
                         f"{re['free_outside_reference_m3']:.3f} |")
        lines.append("")
        for key, rev, what in (("correct_free_m3", True, "correct (most first)"),
                               ("incorrect_free_m3", False, "incorrect (least first)")):
            true_full = {n: {key: s["correct_free_m3"] if key == "correct_free_m3" else _true_incorrect(s)}
                         for n, s in base["true_full"].items()}
            lines.append(f"- order by {what}: true {' > '.join(_order(true_full, key, rev))}; "
                         f"real {' > '.join(_order(base['real'], key, rev))}")
        lines += ["", "| RC, free-only margin | true incorrect, full (m³) | true incorrect, cut | real incorrect | "
                  "(occupied) | real outside ref. | real correct |", "|---|---|---|---|---|---|---|"]
        for row in r["rows"]:
            tf, tc, re = row["true_full"]["RC"], row["true_cut"]["RC"], row["real"]["RC"]
            lines.append(f"| {row['margin']:g} σ | {_true_incorrect(tf):.3f} | {_true_incorrect(tc):.3f} | "
                         f"{re['incorrect_free_m3']:.3f} | {re['incorrect_occupied_m3']:.3f} | "
                         f"{re['free_outside_reference_m3']:.3f} | {re['correct_free_m3']:.2f} |")
        lines.append("")
    return "\n".join(lines)


def plot(results: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(max(6.0, 4.6 * len(results)), 4.2), squeeze=False)
    for ax, r in zip(axes[0], results):
        m = [row["margin"] for row in r["rows"]]

        def series(kind, total):
            """RC's incorrect free space per margin (``total``: plus the part outside the reference)."""
            return [_true_incorrect(row[kind]["RC"]) if total else row[kind]["RC"]["incorrect_free_m3"]
                    for row in r["rows"]]

        ax.plot(m, series("true_full", True), "o-", color="k", label="true (GT reference), full frames")
        ax.plot(m, series("true_cut", True), "s--", color="#777777", label="true (GT reference), cut frames")
        ax.plot(m, series("real", False), "o-", color="#d62728", label="real protocol: incorrect")
        ax.plot(m, [row["real"]["RC"]["free_outside_reference_m3"] for row in r["rows"]], "^:", color="#1f77b4",
                label="real protocol: outside reference")
        ax.set_yscale("symlog", linthresh=0.01)
        ax.set_xlabel("free-only margin (σ)")
        ax.set_ylabel("RC free space (m³)")
        ax.set_title(f"{r['scene']} ({r['frames']} frames, cut {r['range_cut']:g} m)", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("RC's incorrect free space against free-only margin:\nground-truth protocol (black, grey) and "
                 "real-data protocol (red, blue)", fontsize=10)
    fig.tight_layout()
    try:
        return write_figure_png(path, fig, dpi=110)
    finally:
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenes", nargs="*", help="synthetic sequences (pdcmap synth)")
    p.add_argument("--out", required=True)
    p.add_argument("--frames", type=int, default=None)
    p.add_argument("--voxel-size", type=float, default=0.03)
    p.add_argument("--range-cut", type=float, default=3.0)
    p.add_argument("--margins", default="0,0.5,1,2")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--keep", action="store_true",
                   help="keep the scenes OUT/real_protocol_check.json already has with the same settings")
    p.add_argument("--tables-only", action="store_true",
                   help="only rewrite the tables and the figure from OUT/real_protocol_check.json")
    args = p.parse_args(argv)
    margins = [float(v) for v in args.margins.split(",")]
    if 1.0 not in margins:
        margins.append(1.0)
    out = Path(args.out)
    if args.tables_only:
        results = json.loads((out / "real_protocol_check.json").read_text())
    else:
        done = json.loads((out / "real_protocol_check.json").read_text()) if (
            args.keep and (out / "real_protocol_check.json").is_file()) else []
        results = []
        for scene in args.scenes:
            settings = {"scene": Path(scene).name, "voxel_size": args.voxel_size, "range_cut": args.range_cut}
            earlier = [r for r in done if all(r[k] == v for k, v in settings.items())
                       and (args.frames is None or r["frames"] == args.frames)
                       and sorted(row["margin"] for row in r["rows"]) == sorted(margins)]
            if earlier:
                print(f"{settings['scene']}: kept from the earlier run", flush=True)
                results.append(earlier[0])
            else:
                results.append(check_scene(Path(scene), out / Path(scene).name, args.frames, args.voxel_size,
                                           args.range_cut, margins, args.seed))
            atomic_write_text(out / "real_protocol_check.json", json.dumps(results, indent=1))
    md = markdown(results)
    atomic_write_text(out / "real_protocol_check.md", md)
    plot(results, out / "real_protocol_check.png")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
