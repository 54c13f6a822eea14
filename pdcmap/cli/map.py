"""``pdcmap map SEQ --strategy RC --out DIR``: map a sequence with one fusion strategy.

Writes ``DIR/map.pdcmap`` (the map), ``DIR/map_mesh.ply``, cross-sections
``DIR/map_section_{z,x,y}.png`` and ``DIR/frames.csv`` (free/occupied volume per frame).
Checkpoints go to ``DIR/checkpoint/`` every ``--every`` frames; ``--resume`` continues an
interrupted run from the last one.
"""

from __future__ import annotations

import argparse
import time

from pdcmap.cli._common_args import FOLDER, add_progress_option, declare_outputs, finite_real, non_negative_int
from pdcmap.cli._mapping_args import (add_mapping_options, add_single_strategy_arguments, fusion_config_from_args,
                                      single_strategy_inputs, warn_if_empty)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("map", help="map a sequence with one fusion strategy",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_single_strategy_arguments(p)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--every", type=non_negative_int, default=50, metavar="N", help="save a checkpoint every N frames")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    p.add_argument("--section-height", type=finite_real, default=None, metavar="Z",
                   help="height (m) of the horizontal cross-section (default: mean camera height)")
    add_progress_option(p)
    add_mapping_options(p)
    declare_outputs(p, out=("--out", FOLDER))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pdcmap.evaluation.outputs import write_map_outputs
    from pdcmap.evaluation.runner import map_sequence

    t0 = time.perf_counter()
    strategy, sequence, config, completion = single_strategy_inputs(args)
    result = map_sequence(sequence, strategy, config, args.out, completion=completion,
                          fusion=fusion_config_from_args(args), save_every=args.every,
                          resume=args.resume, progress=not args.no_progress)
    written = write_map_outputs(result.maps[strategy], args.out, sequence,
                                section_height=args.section_height)
    last = [r for r in result.records if r.track == strategy][-1]
    warn_if_empty(strategy, last.free_m3, last.occupied_m3, result.frames, config)
    print(f"{strategy}: {result.frames} frames"
          + (f" (resumed at frame {result.resumed_from})" if result.resumed_from else "")
          + f", free {last.free_m3:.2f} m^3, occupied {last.occupied_m3:.2f} m^3, "
          f"{time.perf_counter() - t0:.1f} s")
    print(f"wrote {args.out}/map.pdcmap, {written['mesh'].name}, frames.csv and cross-sections")
    return 0
