"""``pdcmap train-range [--config CFG.yaml] [--resume]``: train a beyond-range classifier."""

from __future__ import annotations

import argparse

from pdcmap.cli._head_training import add_head_training_arguments, run_head_training


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train-range",
        help="train the beyond-range classifier of the fusion's range floor",
        description="Train a classifier on a frozen completion model (pdcmap.completion.beyond_range): the "
                    "probability that a hole pixel's surface lies beyond its view's range (the sensor's, or "
                    "a range cut's), learnt on synthetic frames with their own holes, range cuts and "
                    "transplanted holes. The fusion carves such pixels to the sensor's range (FusionConfig."
                    "range_floor). Writes the classifier (out) and out.last.pt; an interrupted run "
                    "continues with --resume.",
    )
    add_head_training_arguments(p, "training configuration (default: BeyondRangeTrainConfig's defaults, "
                                   "as pdcmap/configs/beyond_range.yaml)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.train_beyond_range import (BeyondRangeTrainConfig, load_beyond_range_train_config,
                                                      train_beyond_range)

    return run_head_training(args, BeyondRangeTrainConfig, load_beyond_range_train_config, train_beyond_range,
                             "beyond-range classifier")
