"""``pdcmap demo --out out/demo``: the whole pipeline on a bundled synthetic sequence.

Generates a seeded synthetic sequence of a large hall whose far walls lie beyond the
sensor's 6 m range, completes it with the shipped default model
(``pdcmap/models/default.pt``), runs the paper's evaluation with all five fusion
strategies and writes the report to ``OUT/report.html`` / ``OUT/report.md``. Sized to
finish within 15 minutes on a 2-core machine; re-running reuses the generated sequence
and completion.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pdcmap.cli._common_args import FOLDER, declare_outputs, frame_count, positive_real, seed_int, size_type
from pdcmap.cli._tables import print_claims, print_evaluation_table
from pdcmap.errors import CheckpointError

DEMO_FAMILY = "hall"
DEMO_SEED = 7
DEMO_FRAMES = 240
DEMO_SIZE = (320, 240)
DEMO_VOXEL = 0.03


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("demo", help="generate, complete, map and evaluate a synthetic hall",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--frames", type=frame_count, default=DEMO_FRAMES, help=f"sequence length (default {DEMO_FRAMES})")
    p.add_argument("--family", default=DEMO_FAMILY, help=f"scene family (default {DEMO_FAMILY})")
    p.add_argument("--seed", type=seed_int, default=DEMO_SEED, help=f"scene seed (default {DEMO_SEED})")
    p.add_argument("--size", type=size_type("320x240", minimum=16), default=DEMO_SIZE, metavar="WxH",
                   help=f"image size (default {DEMO_SIZE[0]}x{DEMO_SIZE[1]})")
    p.add_argument("--voxel-size", type=positive_real, default=DEMO_VOXEL, help=f"map voxel (default {DEMO_VOXEL} m)")
    p.add_argument("--checkpoint", default=None, help="completion model (default: the shipped model)")
    p.add_argument("--no-progress", action="store_true")
    declare_outputs(p, out=("--out", FOLDER))
    p.set_defaults(func=run)


def default_model_path() -> Path:
    return Path(__file__).resolve().parents[1] / "models" / "default.pt"


def run(args: argparse.Namespace) -> int:
    from pdcmap.evaluation.demo import run_demo

    checkpoint = Path(args.checkpoint) if args.checkpoint else default_model_path()
    if not checkpoint.is_file():
        raise CheckpointError(checkpoint, "the shipped default completion model is missing; train one with "
                                          "`pdcmap train` (see pdcmap/models/) or pass --checkpoint")
    t0 = time.perf_counter()
    summary = run_demo(Path(args.out), family=args.family, seed=args.seed, n_frames=args.frames,
                       size=tuple(args.size), voxel_size=args.voxel_size,
                       checkpoint=None if args.checkpoint is None else checkpoint,
                       progress=not args.no_progress)
    elapsed = time.perf_counter() - t0
    print_evaluation_table(summary["results"])
    print_claims(summary["results"])
    print(f"demo finished in {elapsed / 60:.1f} min ({elapsed:.0f} s); "
          f"report: {summary['report']['html']} (Markdown: {summary['report']['markdown']})")
    return 0
