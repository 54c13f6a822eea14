"""``pdcmap discover SEQ --strategies R,RC --out DIR``: free space discovered on real data.

For sequences without ground truth (e.g. TUM RGB-D): the free space each strategy has
discovered after 25/50/75/100 % of the sequence (the paper's Table II), the curve over
the frames and the final cross-sections, as a report and ``DIR/results.json``.
"""

from __future__ import annotations

import argparse

from pdcmap.cli._mapping_args import (add_evaluation_options, add_mapping_options, completion_from_args,
                                      evaluation_config, map_config_from_args, open_for_evaluation,
                                      warn_if_empty)
from pdcmap.cli._tables import print_discover_table


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("discover", help="free space discovered per strategy (real data)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_evaluation_options(p, "R,RC")
    add_mapping_options(p, default_preset="tum")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pdcmap.evaluation.protocol import discover
    from pdcmap.evaluation.report import write_report

    sequence = open_for_evaluation(args)
    config = evaluation_config(args)
    map_config = map_config_from_args(args, sequence)
    completion = completion_from_args(args, config.strategies)
    results = discover(sequence, map_config, args.out, completion=completion, config=config,
                       resume=args.resume, progress=not args.no_progress)
    for name, found in results.strategies.items():
        warn_if_empty(name, found.free_m3_at["100"], found.occupied_m3, results.frames, map_config)
    written = write_report(args.out, results)
    print_discover_table(results)
    print(f"report: {written['html']} and {written['markdown']}; numbers in {args.out}/results.json")
    return 0
