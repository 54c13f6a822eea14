"""Completion checkpoints side by side, region by region (issue 12).

For each synthetic sequence with ground truth (range holes and other holes apart) and for
a real sequence with its depth hidden (range cuts and transplanted holes, as ``pdcmap
evaluate-real`` hides it), the hole-pixel RMSE of every checkpoint, its ratio to the
nearest-valid fill on the same pixels, and the share of those pixels within 1 / 2 sigma
(:func:`pdcmap.completion.evaluate.evaluate_completion`; the networks' own sigma, no
calibration). Each sequence is scored on its own: a model that helps one scene style and
hurts another shows it. Usage::

    python benchmarks/compare_checkpoints.py --checkpoint shipped=default \\
        --checkpoint laplace=runs/finetune_laplace/model.pt \\
        --synthetic HELDOUT_SEQ... [--real TEDDY] [--stride 20] [--real-stride 10]

Prints one markdown table row per sequence and region.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.cli._common_args import named_path  # noqa: E402
from pdcmap.completion.baselines import get_baseline  # noqa: E402
from pdcmap.completion.evaluate import CompletionEvalConfig, evaluate_completion, evaluate_hidden  # noqa: E402
from pdcmap.completion.pipeline import CompletionPipeline  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402

NEAREST = "nearest"


def parse_checkpoint(text: str) -> tuple[str, str | None]:
    """``NAME=PATH`` (``PATH`` 'default': the shipped model) -> ``(NAME, path or None)``."""
    name, path = named_path(text)
    return name, None if path == "default" else path


def row(label: str, region: str, results) -> str:
    """One table row: nearest's RMSE, then each checkpoint's RMSE (ratio), 1 / 2 sigma shares."""
    base = results[NEAREST].metrics(region)["rmse"]
    cells = [f"{base:.3f}"]
    for name, r in results.items():
        if name == NEAREST:
            continue
        m = r.metrics(region)
        cells.append(f"{m['rmse']:.3f} ({m['rmse'] / base:.2f}x), {100 * m['calib_1sigma']:.0f} / "
                     f"{100 * m['calib_2sigma']:.0f} %")
    return f"| {label} | {region.replace('_', ' ')} | " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", action="append", type=parse_checkpoint, required=True, metavar="NAME=PT",
                    help="a completion model to score (repeat; PT 'default' = the shipped model)")
    ap.add_argument("--synthetic", nargs="*", default=[], help="sequences with ground truth")
    ap.add_argument("--real", default=None, help="a real sequence (its depth is hidden)")
    ap.add_argument("--stride", type=int, default=20, help="every N-th frame of the synthetic sequences")
    ap.add_argument("--real-stride", type=int, default=10, help="every N-th frame of the real sequence")
    ap.add_argument("--hide", default="range:2,range:3,transplant", help="hide modes of the real sequence")
    args = ap.parse_args()
    methods = {name: CompletionPipeline.from_checkpoint(path, calibrated=False) for name, path in args.checkpoint}
    if NEAREST in methods:
        sys.exit(f"{NEAREST!r} names the baseline; call the checkpoint something else")
    methods[NEAREST] = get_baseline(NEAREST)
    names = [n for n in methods if n != NEAREST]
    print("| data | holes | nearest RMSE (m) | " + " | ".join(f"{n}: RMSE (m), within 1 / 2 sigma" for n in names)
          + " |")
    print("|---|---|---|" + "---|" * len(names))
    for path in args.synthetic:
        seq = open_sequence(path)
        res = evaluate_completion([seq], methods, CompletionEvalConfig(stride=args.stride), progress=False).methods
        for region in ("range_holes", "other_holes"):
            print(row(Path(path).name, region, res), flush=True)
    if args.real:
        hidden = evaluate_hidden(open_sequence(args.real), args.hide.split(","), methods,
                                 CompletionEvalConfig(stride=args.real_stride))
        for mode, res in hidden.items():
            print(row(f"{Path(args.real).name}, {mode}", "holes", res), flush=True)


if __name__ == "__main__":
    main()
