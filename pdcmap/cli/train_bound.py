"""``pdcmap train-bound [--config CFG.yaml] [--resume]``: train a learned lower bound."""

from __future__ import annotations

import argparse

from pdcmap.cli._head_training import add_head_training_arguments, run_head_training


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train-bound",
        help="train a lower-bound head for a completion model (pdcmap complete --bound)",
        description="Train a quantile head on a frozen completion model (pdcmap.completion.bound): for each "
                    "level q, a per-pixel depth below which the true depth lies with probability q, learnt "
                    "on synthetic frames with their own holes, range cuts and transplanted holes. Writes the "
                    "head file (out) and out.last.pt; an interrupted run continues with --resume.",
    )
    add_head_training_arguments(p, "training configuration (default: BoundTrainConfig's defaults, "
                                   "as pdcmap/configs/bound.yaml)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.train_bound import BoundTrainConfig, load_bound_train_config, train_lower_bound

    return run_head_training(args, BoundTrainConfig, load_bound_train_config, train_lower_bound,
                             "lower-bound head")
