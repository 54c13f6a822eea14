"""The command line of the heads trained on a frozen completion model (``pdcmap
train-bound``, ``pdcmap train-range``): one set of options, one way to run."""

from __future__ import annotations

import argparse
import contextlib
from typing import Callable

from pdcmap.cli._common_args import FILE, add_progress_option, declare_outputs, guard_output, with_options


def add_head_training_arguments(p: argparse.ArgumentParser, config_help: str) -> None:
    """``--config``, ``--checkpoint``, ``--out``, ``--resume`` and the progress option."""
    p.add_argument("--config", default=None, metavar="CFG.yaml", help=config_help)
    p.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="the completion model (default: the configuration's, else the shipped model)")
    p.add_argument("--out", default=None, metavar="FILE.pt", help="override the configuration's out")
    p.add_argument("--resume", action="store_true", help="continue from out.last.pt")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FILE))


def run_head_training(args: argparse.Namespace, default_config: Callable, load_config: Callable,
                      train: Callable, what: str) -> int:
    """Load the configuration (``--config`` or the defaults), apply the options, train
    (``train(config, resume=...)`` returns the file written) and say where it is."""
    cfg = load_config(args.config) if args.config else default_config()
    cfg = with_options(cfg, args, checkpoint="checkpoint", out="out")
    # --out is checked by main(); the configuration's out is checked here
    guard = contextlib.nullcontext() if args.out else guard_output(cfg.out, "the configuration's out", FILE)
    with guard:
        path = train(cfg, resume=args.resume)
    print(f"trained {what}: {path}")
    return 0
