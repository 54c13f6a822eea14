"""The ``geometry`` completion with and without its plane priors (issue 12's ablation).

Runs :class:`pdcmap.completion.geometric.GeometryCompletion` with the default
:class:`~pdcmap.completion.geometric.GeometryConfig` and with ``prior_weight=0`` (no
room-plane depth in the solve; everything else the same), and the nearest-valid fill; with
``--residual-without-priors PT`` also the ``residual`` method twice: a model on the default
geometry (the shipped one, or ``--residual PT``) and the model PT trained on the geometry
without plane priors (``pdcmap train-residual --config
pdcmap/configs/residual_no_plane_priors.yaml``); with ``--network`` the shipped network
first, so that one run gives every row of the README's completion ablation. On
synthetic sequences with ground truth (range holes and other holes apart) and on a real
sequence with its depth hidden (range cuts and transplanted holes, as ``pdcmap
evaluate-real`` hides it). Prints hole RMSE in metres. Usage::

    python benchmarks/plane_priors.py --synthetic HELDOUT_SEQ... [--real TEDDY] [--stride 10] \
        [--network] [--residual-without-priors runs/residual_no_plane_priors/model.pt [--residual PT]]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.baselines import get_baseline  # noqa: E402
from pdcmap.completion.evaluate import CompletionEvalConfig, evaluate_completion, evaluate_hidden  # noqa: E402
from pdcmap.completion.geometric import GeometryCompletion, GeometryConfig  # noqa: E402
from pdcmap.completion.pipeline import CompletionPipeline  # noqa: E402
from pdcmap.completion.residual import ResidualCompletion  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402


def methods(residual_without_priors: str | None = None, residual: str | None = None, network: bool = False) -> dict:
    out = {"network": CompletionPipeline.from_checkpoint(None, calibrated=False)} if network else {}
    out.update({"geometry": GeometryCompletion(GeometryConfig()),
                "without plane priors": GeometryCompletion(GeometryConfig(prior_weight=0.0))})
    if residual_without_priors:
        out["residual"] = ResidualCompletion.from_checkpoint(residual)
        without = ResidualCompletion.from_checkpoint(residual_without_priors)
        if without.geometry.config.prior_weight != 0:
            sys.exit(f"{residual_without_priors} was trained on a geometry with plane priors "
                     f"(prior_weight {without.geometry.config.prior_weight})")
        out["residual without plane priors"] = without
    return {**out, "nearest": get_baseline("nearest")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--synthetic", nargs="*", default=[], help="sequences with ground truth")
    ap.add_argument("--real", default=None, help="a real sequence (its depth is hidden)")
    ap.add_argument("--stride", type=int, default=10, help="every N-th frame of the synthetic sequences")
    ap.add_argument("--real-stride", type=int, default=5, help="every N-th frame of the real sequence")
    ap.add_argument("--hide", default="range:2,range:3,transplant", help="hide modes of the real sequence")
    ap.add_argument("--residual-without-priors", metavar="PT", help="a residual model trained without plane priors")
    ap.add_argument("--residual", metavar="PT", help="the residual model with them (default: the shipped one)")
    ap.add_argument("--network", action="store_true", help="also the shipped completion network")
    args = ap.parse_args()
    chosen = methods(args.residual_without_priors, args.residual, args.network)
    names = list(chosen)
    print("| data | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    if args.synthetic:
        seqs = [open_sequence(p) for p in args.synthetic]
        res = evaluate_completion(seqs, chosen, CompletionEvalConfig(stride=args.stride), progress=False).methods
        for region in ("range_holes", "other_holes"):
            print(f"| synthetic, {region.replace('_', ' ')} | "
                  + " | ".join(f"{r.metrics(region)['rmse']:.3f}" for r in res.values()) + " |", flush=True)
    if args.real:
        hidden = evaluate_hidden(open_sequence(args.real), args.hide.split(","), chosen,
                                 CompletionEvalConfig(stride=args.real_stride))
        for mode, res in hidden.items():
            print(f"| real, {mode} | " + " | ".join(f"{r.metrics('holes')['rmse']:.3f}" for r in res.values())
                  + " |", flush=True)


if __name__ == "__main__":
    main()
