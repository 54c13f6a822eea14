"""``pdcmap adapt SEQ --out DIR [--frames A:B]``: fine-tune the completion network on a
real sequence by hiding its own depth (no ground truth needed).

The network learns to bring back measured depth hidden from it: range cuts at quantiles
of the sequence's measured depth, and holes transplanted from other frames, blobs and
edge bands, in equal shares (``pdcmap.completion.adapt``). It starts from the shipped
model (or --checkpoint) and writes DIR/model.pt, usable wherever a checkpoint is
(``--checkpoint DIR/model.pt``). Score it on frames it was not adapted on:

    pdcmap adapt SEQ --frames 0:55 --out runs/adapted
    pdcmap evaluate-real SEQ --frames 60: --range-cut 2 --transplant --checkpoint runs/adapted/model.pt --out OUT

A killed or interrupted run continues with --resume.
"""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import (FOLDER, add_progress_option, declare_outputs, frame_range, frames_view,
                                     positive_int, positive_real, seed_int, with_options)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("adapt", help="fine-tune the completion network on a real sequence's own hidden depth",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sequence", help="sequence folder (TUM, ROS bag or pdcmap layout)")
    p.add_argument("--out", required=True, help="run folder (model.pt, checkpoints, log.csv)")
    p.add_argument("--frames", type=frame_range, default=None, metavar="N|A:B",
                   help="adapt on the first N frames, or frames A to B-1 (default all; keep the frames you score apart)")
    p.add_argument("--checkpoint", default=None, metavar="PT",
                   help="model to start from (default: the shipped pdcmap/models/default.pt)")
    p.add_argument("--config", default=None, metavar="CFG.yaml", help="adaptation settings (AdaptConfig, YAML)")
    p.add_argument("--epochs", type=positive_int, default=None, metavar="N", help="passes over the samples (default 3)")
    p.add_argument("--lr", type=positive_real, default=None, metavar="LR", help="peak learning rate (default 3e-4)")
    p.add_argument("--seed", type=seed_int, default=None, metavar="S", help="seed of the masks and the training")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FOLDER))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.adapt import AdaptConfig, adapt_to_sequence, describe_plan, load_adapt_config
    from pdcmap.completion.train import TrainingInterrupted
    from pdcmap.data.open import open_sequence

    cfg = load_adapt_config(args.config) if args.config else AdaptConfig()
    cfg = with_options(cfg, args, out_dir="out", checkpoint="checkpoint", epochs="epochs", lr="lr", seed="seed")
    sequence = frames_view(open_sequence(args.sequence), args.frames)
    print(f"pdcmap adapt: {describe_plan(sequence, cfg)}")
    try:
        model = adapt_to_sequence(sequence, cfg, resume=args.resume)
    except TrainingInterrupted as exc:
        print(f"pdcmap adapt: {exc}")
        return 130
    print(f"adapted model: {model}")
    return 0
