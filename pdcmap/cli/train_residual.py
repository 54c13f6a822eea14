"""``pdcmap train-residual --config CFG.yaml [--resume]``: train the residual completion network."""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import FOLDER, add_progress_option, guard_output, with_options


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train-residual",
        help="train the network that corrects the geometry completion (method 'residual')",
        description="Prepare training samples (the geometry completion of frames with hidden depth) and train "
                    "the residual network described by a YAML configuration (pdcmap/configs/residual.yaml). "
                    "Writes samples/, last.pt and model.pt into the configuration's out_dir; a killed or "
                    "interrupted run continues with --resume (prepared samples are always reused).",
    )
    p.add_argument("--config", required=True, metavar="CFG.yaml", help="training configuration")
    p.add_argument("--resume", action="store_true", help="continue the run in out_dir from last.pt")
    p.add_argument("--out-dir", default=None, metavar="DIR", help="override the configuration's out_dir")
    add_progress_option(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.train import TrainingInterrupted
    from pdcmap.completion.train_residual import load_residual_train_config, train_residual

    cfg = with_options(load_residual_train_config(args.config), args, out_dir="out_dir")
    try:
        with guard_output(cfg.out_dir, "out_dir (--out-dir)", FOLDER):
            model = train_residual(cfg, resume=args.resume)
    except TrainingInterrupted as exc:
        print(f"pdcmap train-residual: {exc}")
        return 130
    print(f"trained residual model: {model}")
    return 0
