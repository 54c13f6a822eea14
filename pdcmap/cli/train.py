"""``pdcmap train --config CFG.yaml [--resume]``: train the completion networks."""

from __future__ import annotations

import argparse
import dataclasses

from pdcmap.cli._common_args import FOLDER, add_progress_option, guard_output, positive_int, seed_int


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train",
        help="train the normal, boundary and completion networks",
        description="Train the networks described by a YAML configuration (see pdcmap/configs/). "
                    "Writes checkpoints (last.pt, best.pt, model.pt), log.csv and TensorBoard logs "
                    "into the configuration's out_dir. A killed or interrupted run continues with "
                    "--resume. Multi-process / multi-GPU: launch with torchrun.",
    )
    p.add_argument("--config", required=True, metavar="CFG.yaml", help="training configuration")
    p.add_argument("--resume", action="store_true", help="continue the run in out_dir from last.pt")
    p.add_argument("--out-dir", default=None, metavar="DIR", help="override the configuration's out_dir")
    p.add_argument("--data-root", default=None, metavar="DIR", help="override data.root")
    p.add_argument("--seed", type=seed_int, default=None, metavar="N",
                   help="override the configuration's seed (another draw of the same recipe: "
                        "weights, crops and batch order)")
    p.add_argument("--stop-after-steps", type=positive_int, default=None, metavar="N", help=argparse.SUPPRESS)
    add_progress_option(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.config import load_train_config
    from pdcmap.completion.train import TrainingInterrupted, train

    overrides = {}
    if args.out_dir:
        overrides["out_dir"] = args.out_dir
    if args.no_progress:
        overrides["progress"] = False
    if args.seed is not None:
        overrides["seed"] = args.seed
    cfg = load_train_config(args.config, overrides)
    if args.data_root:
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, root=args.data_root))
    try:
        with guard_output(cfg.out_dir, "out_dir (--out-dir)", FOLDER):
            model = train(cfg, resume=args.resume, stop_after_steps=args.stop_after_steps)
    except TrainingInterrupted as exc:
        print(f"pdcmap train: {exc}")
        return 130
    print(f"trained model: {model}")
    return 0
