"""``pdcmap evaluate SEQ --strategies R,C,RC-quadratic,RC-maxdepth,RC --out DIR``.

The paper's protocol on a sequence with ground-truth depth (a pdcmap layout written by
``pdcmap synth``): a reference map from the ground-truth depth, one map per strategy,
correct / incorrect free space (m^3) over the frames and at the end, mesh accuracy (m),
the distance to the true scene mesh when ``scene.ply`` exists, cross-sections and a
Markdown/HTML report. All numbers also go to ``DIR/results.json``.
"""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import add_progress_option
from pdcmap.cli._mapping_args import (add_mapping_options, completion_from_args, fusion_config_from_args,
                                      map_config_from_args)


def add_evaluation_options(p: argparse.ArgumentParser, default_strategies: str) -> None:
    p.add_argument("sequence", help="sequence folder")
    p.add_argument("--strategies", default=default_strategies,
                   help=f"comma-separated fusion strategies (default {default_strategies})")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--curve-every", type=int, default=10, metavar="N",
                   help="measure the curves every N frames (default 10)")
    p.add_argument("--every", type=int, default=50, metavar="N", help="checkpoint every N frames")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="use only the first N frames")
    p.add_argument("--section-axis", choices=("x", "y", "z"), default="z")
    p.add_argument("--section-value", type=float, default=None, metavar="M",
                   help="cross-section position (default: mean camera position on that axis)")
    p.add_argument("--section-frame", type=int, default=None, metavar="K",
                   help="take the cross-sections after frame K (0-based; default the last)")
    add_progress_option(p)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="the paper's evaluation against ground-truth depth",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_evaluation_options(p, "R,C,RC-quadratic,RC-maxdepth,RC")
    p.add_argument("--mesh-samples", type=int, default=100_000, metavar="N",
                   help="points sampled on the reference mesh (default 100000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the mesh sampling")
    add_mapping_options(p)
    p.set_defaults(func=run)


def open_for_evaluation(args: argparse.Namespace):
    from pdcmap.data.open import open_sequence

    sequence = open_sequence(args.sequence)
    if args.frames is not None:
        from pdcmap.evaluation.runner import FirstFrames

        sequence = FirstFrames(sequence, args.frames)
    return sequence


def evaluation_config(args: argparse.Namespace):
    from pdcmap.evaluation.fusion import parse_strategies
    from pdcmap.evaluation.protocol import EvaluationConfig

    return EvaluationConfig(strategies=parse_strategies(args.strategies), curve_every=args.curve_every,
                            save_every=args.every, mesh_samples=getattr(args, "mesh_samples", 100_000),
                            seed=getattr(args, "seed", 0), section_axis=args.section_axis,
                            section_value=args.section_value, section_frame=args.section_frame,
                            fusion=fusion_config_from_args(args))


def run(args: argparse.Namespace) -> int:
    from pdcmap.evaluation.protocol import evaluate
    from pdcmap.evaluation.report import check_claims, write_report

    sequence = open_for_evaluation(args)
    config = evaluation_config(args)
    map_config = map_config_from_args(args, sequence)
    completion = completion_from_args(args, config.strategies)
    scene = getattr(sequence, "scene_mesh_path", None)
    results = evaluate(sequence, map_config, args.out, completion=completion, config=config,
                       scene_mesh=scene, resume=args.resume, progress=not args.no_progress)
    written = write_report(args.out, results)
    print_table(results)
    for c in check_claims(results):
        print(f"  {'PASS' if c['passed'] else 'FAIL'}: {c['claim']} ({c['value']})")
    print(f"report: {written['html']} and {written['markdown']}; numbers in {args.out}/results.json")
    return 0


def print_table(results: dict) -> None:
    def f(v, d=3):
        return "n/a" if v is None else f"{v:.{d}f}"

    print(f"{'strategy':<14}{'correct m3':>12}{'incorrect m3':>14}{'mesh acc m':>12}{'scene acc m':>13}")
    for name, e in results["strategies"].items():
        print(f"{name:<14}{f(e['correct_free_m3'], 2):>12}{f(e['incorrect_free_m3']):>14}"
              f"{f(e['mesh_accuracy_m']):>12}{f(e['scene_mesh_accuracy_m']):>13}")
