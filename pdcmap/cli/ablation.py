"""``pdcmap ablation --out DIR``: train the four network variants of the paper's Table I
and report them side by side."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from pdcmap.cli._common_args import FOLDER, declare_outputs, positive_int, positive_real, split_size


def _crop(text: str) -> list[int]:
    """``"HxW"`` -> ``[H, W]`` (the order of the training configs' crop sizes)."""
    try:
        h, w = split_size(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH, got {text!r}") from None
    return [h, w]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "ablation",
        help="train and compare the completion variants (i)-(iv) of the paper's Table I",
        description="Trains, one after another, the depth-only model and the variants (i) two decoders "
                    "c=64, (ii) shared decoder c=48, (iii) two decoders c=48, (iv) = (iii) with encoder and "
                    "depth decoder frozen from the depth-only model, all from pdcmap/configs/ablation_*.yaml "
                    "(same data, schedule, seed and auxiliary networks); evaluates them on the same test "
                    "frames and writes ablation.md, ablation.json and eval/ into --out. A run folder that "
                    "already holds the same configuration's model.pt is reused, one with last.pt resumed.",
    )
    p.add_argument("sequences", nargs="*", metavar="SEQ",
                   help="test sequences with ground truth (default: the test split of the data root)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the table and the evaluation")
    p.add_argument("--config-dir", default=None, metavar="DIR",
                   help="folder with the ablation_*.yaml files (default: the package's)")
    p.add_argument("--runs-dir", default=None, metavar="DIR",
                   help="parent of the run folders (default: the configurations' out_dir, runs/ablation_*)")
    p.add_argument("--data-root", default=None, metavar="DIR", help="override data.root of every run")
    p.add_argument("--width-scale", type=positive_real, default=1.0, metavar="F",
                   help="multiply every base width c by F (e.g. 0.25: c=64/48 -> 16/12)")
    p.add_argument("--train-frames", type=positive_int, default=None, metavar="N",
                   help="override data.max_train_frames")
    p.add_argument("--val-frames", type=positive_int, default=None, metavar="N",
                   help="override data.max_val_frames")
    p.add_argument("--epochs", type=positive_int, default=None, metavar="N", help="override completion.epochs")
    p.add_argument("--crop", type=_crop, default=None, metavar="HxW", help="override completion.size")
    p.add_argument("--batch-size", type=positive_int, default=None, metavar="N", help="override batch_size")
    p.add_argument("--stride", type=positive_int, default=5, metavar="N",
                   help="evaluate every N-th test frame (default 5)")
    p.add_argument("--max-frames", type=positive_int, default=None, metavar="N",
                   help="at most N test frames per sequence")
    p.add_argument("--plots", action="store_true", help="also write the sparsification plots into DIR/eval")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    declare_outputs(p, out=("--out", FOLDER), runs_dir=("--runs-dir", FOLDER))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.ablation import AblationScale, ablation_configs, run_ablation
    from pdcmap.completion.dataset import split_folders
    from pdcmap.completion.evaluate import CompletionEvalConfig
    from pdcmap.data.open import open_sequence
    from pdcmap.errors import ConfigError, DataError

    scale = AblationScale(width_scale=args.width_scale, train_frames=args.train_frames,
                          val_frames=args.val_frames, epochs=args.epochs, crop=args.crop,
                          batch_size=args.batch_size)
    overrides = {"progress": False} if args.no_progress else {}
    configs = ablation_configs(args.config_dir, scale, args.runs_dir, **overrides)
    if args.data_root:
        configs = {k: dataclasses.replace(c, data=dataclasses.replace(c.data, root=args.data_root))
                   for k, c in configs.items()}
    paths = list(args.sequences)
    if not paths:
        root = configs["i"].data.root
        paths = [str(p) for p in split_folders(root, "test")]
        if not paths:
            raise DataError(Path(root) / "test", "no test sequences found; pass SEQ arguments")
    try:
        eval_config = CompletionEvalConfig(stride=args.stride, max_frames=args.max_frames, batch_size=4)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    note = {"width_scale": args.width_scale, **{k: v for k, v in dataclasses.asdict(scale).items()
                                               if v is not None and k != "width_scale"},
            "eval_stride": args.stride}
    result = run_ablation(configs, [open_sequence(p) for p in paths], eval_config,
                          progress=not args.no_progress, scale_note=note)
    written = result.write(args.out, plots=args.plots)
    print(result.markdown())
    print(f"wrote {', '.join(sorted(written))} to {Path(args.out)}")
    return 0 if result.frozen_check else 1
