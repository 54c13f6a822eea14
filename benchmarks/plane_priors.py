"""The ``geometry`` completion with and without its plane priors (issue 12's ablation).

Runs :class:`pdcmap.completion.geometric.GeometryCompletion` with the default
:class:`~pdcmap.completion.geometric.GeometryConfig` and with ``prior_weight=0`` (no
room-plane depth in the solve; everything else the same), and the nearest-valid fill, on
synthetic sequences with ground truth (range holes and other holes apart) and on a real
sequence with its depth hidden (range cuts and transplanted holes, as ``pdcmap
evaluate-real`` hides it). Prints hole RMSE in metres. Usage::

    python benchmarks/plane_priors.py --synthetic HELDOUT_SEQ... [--real TEDDY] [--stride 10]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.baselines import get_baseline  # noqa: E402
from pdcmap.completion.evaluate import CompletionEvalConfig, evaluate_completion  # noqa: E402
from pdcmap.completion.geometric import GeometryCompletion, GeometryConfig  # noqa: E402
from pdcmap.data.hide import HiddenSequence, parse_hide_mode  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402


def methods() -> dict:
    return {"geometry": GeometryCompletion(GeometryConfig()),
            "without plane priors": GeometryCompletion(GeometryConfig(prior_weight=0.0)),
            "nearest": get_baseline("nearest")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--synthetic", nargs="*", default=[], help="sequences with ground truth")
    ap.add_argument("--real", default=None, help="a real sequence (its depth is hidden)")
    ap.add_argument("--stride", type=int, default=10, help="every N-th frame of the synthetic sequences")
    ap.add_argument("--real-stride", type=int, default=5, help="every N-th frame of the real sequence")
    ap.add_argument("--hide", default="range:2,range:3,transplant", help="hide modes of the real sequence")
    args = ap.parse_args()
    print("| data | " + " | ".join(methods()) + " |")
    print("|---|" + "---|" * len(methods()))
    if args.synthetic:
        seqs = [open_sequence(p) for p in args.synthetic]
        res = evaluate_completion(seqs, methods(), CompletionEvalConfig(stride=args.stride), progress=False).methods
        for region in ("range_holes", "other_holes"):
            print(f"| synthetic, {region.replace('_', ' ')} | "
                  + " | ".join(f"{r.metrics(region)['rmse']:.3f}" for r in res.values()) + " |", flush=True)
    if args.real:
        real = open_sequence(args.real)
        for mode in args.hide.split(","):
            hidden = HiddenSequence(real, parse_hide_mode(mode), 0)
            res = evaluate_completion([hidden], methods(), CompletionEvalConfig(stride=args.real_stride),
                                      progress=False).methods
            print(f"| real, {mode} | " + " | ".join(f"{r.metrics('holes')['rmse']:.3f}" for r in res.values())
                  + " |", flush=True)


if __name__ == "__main__":
    main()
