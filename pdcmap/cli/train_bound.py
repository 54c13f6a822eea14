"""``pdcmap train-bound [--config CFG.yaml] [--resume]``: train a learned lower bound."""

from __future__ import annotations

import argparse
import contextlib

from pdcmap.cli._common_args import FILE, add_progress_option, declare_outputs, guard_output, with_options


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train-bound",
        help="train a lower-bound head for a completion model (pdcmap complete --bound)",
        description="Train a quantile head on a frozen completion model (pdcmap.completion.bound): for each "
                    "level q, a per-pixel depth below which the true depth lies with probability q, learnt "
                    "on synthetic frames with their own holes, range cuts and transplanted holes. Writes the "
                    "head file (out) and out.last.pt; an interrupted run continues with --resume.",
    )
    p.add_argument("--config", default=None, metavar="CFG.yaml",
                   help="training configuration (default: BoundTrainConfig's defaults, "
                        "as pdcmap/configs/bound.yaml)")
    p.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="the completion model (default: the configuration's, else the shipped model)")
    p.add_argument("--out", default=None, metavar="FILE.pt", help="override the configuration's out")
    p.add_argument("--resume", action="store_true", help="continue from out.last.pt")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FILE))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.train_bound import BoundTrainConfig, load_bound_train_config, train_lower_bound

    cfg = load_bound_train_config(args.config) if args.config else BoundTrainConfig()
    cfg = with_options(cfg, args, checkpoint="checkpoint", out="out")
    # --out is checked by main(); the configuration's out is checked here
    guard = contextlib.nullcontext() if args.out else guard_output(cfg.out, "the configuration's out", FILE)
    with guard:
        path = train_lower_bound(cfg, resume=args.resume)
    print(f"trained lower-bound head: {path}")
    return 0
