"""``pdcmap evaluate SEQ --strategies R,C,RC-quadratic,RC-maxdepth,RC --out DIR``.

The paper's protocol on a sequence with ground-truth depth (a pdcmap layout written by
``pdcmap synth``): a reference map from the ground-truth depth, one map per strategy,
correct / incorrect free space (m^3) over the frames and at the end, mesh accuracy (m),
the distance to the true scene mesh when ``scene.ply`` exists, cross-sections and a
Markdown/HTML report. All numbers also go to ``DIR/results.json``.
"""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import integer, seed_int
from pdcmap.cli._mapping_args import (add_evaluation_options, add_mapping_options, completion_from_args,
                                      evaluation_config, map_config_from_args, open_for_evaluation,
                                      warn_if_empty)
from pdcmap.cli._tables import print_claims, print_evaluation_table

#: More points than this on the reference mesh would take gigabytes and add no precision.
MAX_MESH_SAMPLES = 10_000_000


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="the paper's evaluation against ground-truth depth",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_evaluation_options(p, "R,C,RC-quadratic,RC-maxdepth,RC")
    p.add_argument("--mesh-samples", type=integer(at_least=1, at_most=MAX_MESH_SAMPLES), default=100_000,
                   metavar="N", help="points sampled on the reference mesh (default 100000)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the mesh sampling")
    add_mapping_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pdcmap.evaluation.protocol import evaluate
    from pdcmap.evaluation.report import write_report

    sequence = open_for_evaluation(args)
    config = evaluation_config(args)
    map_config = map_config_from_args(args, sequence)
    completion = completion_from_args(args, config.strategies)
    results = evaluate(sequence, map_config, args.out, completion=completion, config=config,
                       scene_mesh=sequence.scene_mesh_path, resume=args.resume, progress=not args.no_progress)
    for name, scores in results.strategies.items():
        warn_if_empty(name, scores.free_m3, scores.occupied_m3, results.frames, map_config)
    written = write_report(args.out, results)
    print_evaluation_table(results)
    print_claims(results)
    print(f"report: {written['html']} and {written['markdown']}; numbers in {args.out}/results.json")
    return 0
