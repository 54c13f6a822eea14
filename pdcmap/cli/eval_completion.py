"""``pdcmap eval-completion SEQ... --out DIR``: completion metrics against ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from pdcmap.cli._common_args import FOLDER, add_progress_option, declare_outputs, positive_int, seed_int
from pdcmap.errors import ConfigError


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "eval-completion",
        help="evaluate depth completion (network and baselines) on sequences with ground-truth depth",
        description="RMSE, MAE, delta thresholds, SSIM, AUSE (RMSE and MAE, with sparsification plots) and "
                    "calibration of the network and the classical baselines, on all pixels with valid "
                    "ground truth and on hole pixels (raw depth invalid). Writes results.md (a table like "
                    "the paper's Table I), results.json and sparsification_*.png into --out.",
    )
    p.add_argument("sequences", nargs="+", metavar="SEQ", help="sequences with ground-truth depth")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the table, plots and results.json")
    p.add_argument("--checkpoint", action="append", default=None, metavar="[NAME=]PATH",
                   help="network checkpoint to evaluate; repeat to compare several (default: the shipped "
                        "model, named 'network')")
    p.add_argument("--no-network", action="store_true", help="evaluate the baselines only")
    p.add_argument("--baselines", default="ipbasic,telea", metavar="LIST",
                   help="comma-separated methods without a checkpoint (default ipbasic,telea; also nearest and "
                        "geometry and hybrid (geometry + the shipped network); 'none' for none)")
    p.add_argument("--max-frames", type=positive_int, default=None, metavar="N", help="at most N frames per sequence")
    p.add_argument("--stride", type=positive_int, default=1, metavar="N", help="every N-th frame (default 1)")
    p.add_argument("--batch-size", type=positive_int, default=4, metavar="N",
                   help="frames per network call (default 4)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the random sparsification order")
    p.add_argument("--max-pixels", type=positive_int, default=5_000_000, metavar="N",
                   help="pixels kept per method and region for AUSE (uniform subsample beyond)")
    p.add_argument("--no-plots", action="store_true", help="skip the sparsification plots")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FOLDER))
    p.set_defaults(func=run)
    return p


def _checkpoint_methods(specs: list[str] | None) -> dict[str, str | None]:
    if not specs:
        return {"network": None}
    out: dict[str, str | None] = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep:
            name, path = Path(spec).stem, spec
        if name in out:
            name = f"{name}-{len(out)}"
        out[name] = path
    return out


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.evaluate import CompletionEvalConfig, evaluate_completion
    from pdcmap.completion.sources import completion_method
    from pdcmap.data.open import open_sequence

    methods = {}
    if not args.no_network:
        for name, path in _checkpoint_methods(args.checkpoint).items():
            methods[name] = completion_method("network", path).completer
    elif args.checkpoint:
        raise ConfigError("--checkpoint and --no-network contradict each other")
    names = [] if args.baselines.strip().lower() in ("", "none") else [
        b.strip() for b in args.baselines.split(",") if b.strip()]
    for name in names:
        if name in methods:
            raise ConfigError(f"method name {name!r} is used twice")
        methods[name] = completion_method(name).completer
    if not methods:
        raise ConfigError("nothing to evaluate: no network (--no-network) and no baseline")
    config = CompletionEvalConfig(seed=args.seed, max_pixels=args.max_pixels, max_frames=args.max_frames,
                                  stride=args.stride, batch_size=args.batch_size)
    sequences = [open_sequence(s) for s in args.sequences]
    evaluation = evaluate_completion(sequences, methods, config, progress=not args.no_progress)
    written = evaluation.write(args.out, plots=not args.no_plots)
    print(evaluation.markdown())
    print(f"wrote {', '.join(sorted(written))} to {Path(args.out)}")
    return 0
