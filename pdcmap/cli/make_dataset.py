"""``pdcmap make-dataset OUT``: generate a synthetic train / val / test set."""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import (FOLDER, add_progress_option, declare_outputs, frame_count, non_negative_int,
                                     positive_int, seed_int, size_type)
from pdcmap.data.scenes import SCENE_FAMILIES  # loaded for the parser anyway (synth --scene)
from pdcmap.errors import ConfigError


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "make-dataset",
        help="generate a synthetic training set (train/val/test split by scene seed)",
        description="Render procedural indoor scenes with the synthetic generator into OUT/train, "
                    "OUT/val and OUT/test (one pdcmap-layout sequence per scene; the splits never share "
                    "a scene seed) and write OUT/dataset.yaml. Re-running resumes: finished sequences "
                    "are kept.",
    )
    p.add_argument("out", metavar="OUT", help="data set folder")
    p.add_argument("--train-scenes", type=non_negative_int, default=40, metavar="N",
                   help="training scenes (default 40)")
    p.add_argument("--val-scenes", type=non_negative_int, default=6, metavar="N", help="validation scenes (default 6)")
    p.add_argument("--test-scenes", type=non_negative_int, default=6, metavar="N", help="test scenes (default 6)")
    p.add_argument("--frames", type=frame_count, default=50, metavar="N", help="frames per scene (default 50)")
    p.add_argument("--size", type=size_type("320x240", minimum=16), default=(320, 240), metavar="WxH",
                   help="image size (default 320x240)")
    p.add_argument("--seed", type=seed_int, default=0, help="base scene seed (default 0)")
    p.add_argument("--families", default=None, metavar="A,B",
                   help="comma-separated scene families (default: all)")
    p.add_argument("--workers", type=positive_int, default=1, metavar="N",
                   help="sequences generated in parallel processes (default 1)")
    add_progress_option(p)
    declare_outputs(p, out=("OUT", FOLDER))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.dataset import make_dataset

    families = [f.strip() for f in args.families.split(",") if f.strip()] if args.families else None
    if families:
        unknown = sorted(set(families) - set(SCENE_FAMILIES))
        if unknown:
            raise ConfigError(f"unknown scene families {unknown}; known: {list(SCENE_FAMILIES)}")
    out = make_dataset(args.out, args.train_scenes, args.val_scenes, args.test_scenes, args.frames,
                       size=args.size, seed=args.seed, families=families, progress=not args.no_progress,
                       workers=args.workers)
    print(f"data set written to {out}")
    return 0
