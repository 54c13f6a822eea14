"""``pdcmap evaluate-real SEQ --range-cut D [--transplant] [--holes blobs,edges,grazing] --out DIR``.

Evaluation on a real sequence without ground truth: hide some of its measured depth
(everything beyond D m; the holes of other frames of the sequence; synthetic hole
shapes), complete the frames without it, and score

- the completion on the hidden pixels (RMSE, MAE, delta < 1.25, share within 1 / 2
  sigma, AUSE; per hide mode and per depth bin) for the network and the baselines
  (nearest-valid fill, Telea, IP-Basic);
- the maps: a reference map from the full raw depth of every frame, and R and RC (or
  --strategies) from the hidden frames: correct / incorrect free space against the
  reference, free space where the reference never looked (apart: neither right nor
  wrong), mesh accuracy against the reference mesh.

Modes are listed range cuts first (as given), then transplant, then --holes; the
first is the primary one (the top-level numbers of DIR/results.json). Works on TUM,
ROS bag and pdcmap layouts; any ground truth a sequence has is ignored. A report
(report.md, report.html, figures/) and every number in DIR/results.json; --resume
continues an interrupted run. Cheaper runs: --stride (completion frames), --voxel-size,
--map-modes, --baselines, --no-network.
"""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import integer, positive_int, positive_real, seed_int
from pdcmap.cli._mapping_args import (add_evaluation_options, add_mapping_options, evaluation_config,
                                      map_config_from_args, open_for_evaluation)
from pdcmap.cli._tables import print_real_tables
from pdcmap.cli.evaluate import MAX_MESH_SAMPLES
from pdcmap.errors import ConfigError

DEFAULT_BASELINES = "nearest,telea,ipbasic"
SYNTHETIC_HOLES = ("blobs", "edges", "grazing")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("evaluate-real", help="score completion and maps on real data by hiding real depth",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_evaluation_options(p, "R,RC")
    g = p.add_argument_group("hiding depth")
    g.add_argument("--range-cut", type=positive_real, action="append", default=[], metavar="D",
                   help="hide every measurement beyond D m (repeatable: --range-cut 2 --range-cut 3)")
    g.add_argument("--transplant", action="store_true",
                   help="hide the pixels that another frame of the sequence (drawn at random, at least a "
                        "quarter of the sequence away) has no depth for")
    g.add_argument("--holes", default=None, metavar="LIST",
                   help=f"synthetic hole shapes, comma-separated: {', '.join(SYNTHETIC_HOLES)}")
    g.add_argument("--map-modes", default="all", metavar="LIST",
                   help="hide modes to build maps for (names such as range2m, transplant; 'all' (default) "
                        "or 'none' for completion scores only)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the hide masks and of the mesh sampling")
    p.add_argument("--mesh-samples", type=integer(at_least=1, at_most=MAX_MESH_SAMPLES), default=100_000,
                   metavar="N", help="points sampled on the reference mesh (default 100000)")
    s = p.add_argument_group("completion scores")
    s.add_argument("--stride", type=positive_int, default=1, metavar="N", help="score every N-th frame (default 1)")
    s.add_argument("--score-frames", type=positive_int, default=None, metavar="N",
                   help="score at most N frames (after --stride)")
    s.add_argument("--baselines", default=DEFAULT_BASELINES, metavar="LIST",
                   help=f"methods without a checkpoint to score (default {DEFAULT_BASELINES}; also geometry, hybrid; "
                        "'none' for none)")
    s.add_argument("--no-network", action="store_true", help="do not score the network")
    add_mapping_options(p, default_preset="tum")
    p.set_defaults(func=run)


def hide_modes_from_args(args: argparse.Namespace) -> list:
    """The :class:`~pdcmap.data.hide.HideMode` list: range cuts, transplant, then --holes."""
    from pdcmap.data.hide import HideMode

    modes = [HideMode("range", d) for d in args.range_cut]
    if args.transplant:
        modes.append(HideMode("transplant"))
    if args.holes:
        for name in (h.strip().lower() for h in args.holes.split(",") if h.strip()):
            if name not in SYNTHETIC_HOLES:
                raise ConfigError(f"--holes: unknown hole shape {name!r}; choose from {', '.join(SYNTHETIC_HOLES)}")
            modes.append(HideMode(name))
    if not modes:
        raise ConfigError("give at least one hide mode: --range-cut D, --transplant or --holes LIST")
    return modes


def _map_modes(text: str) -> list[str] | None:
    key = text.strip().lower()
    if key == "all":
        return None
    if key == "none":
        return []
    return [m.strip() for m in text.split(",") if m.strip()]


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.sources import completion_method, completion_source
    from pdcmap.evaluation.fusion import NEEDS_COMPLETION
    from pdcmap.evaluation.real import RealEvaluationConfig, evaluate_real
    from pdcmap.evaluation.report import write_real_report

    if args.completion is not None:
        raise ConfigError("--completion: evaluate-real completes the frames with their depth hidden itself (a "
                          "`pdcmap complete` folder holds completions of the full frames, which saw the hidden "
                          "depth); give --checkpoint or --method")
    if args.checkpoint is not None and args.method is not None:
        raise ConfigError("give only one of --checkpoint and --method")
    modes = hide_modes_from_args(args)
    sequence = open_for_evaluation(args)
    evaluation = evaluation_config(args)
    config = RealEvaluationConfig(modes=modes, map_modes=_map_modes(args.map_modes), seed=args.seed,
                                  stride=args.stride, max_frames=args.score_frames, evaluation=evaluation)
    mapped = bool(config.mapped)
    map_config = map_config_from_args(args, sequence) if mapped else None
    map_completion = None
    if mapped and any(s in NEEDS_COMPLETION for s in evaluation.strategies):
        map_completion = completion_source(None, args.checkpoint, args.method, needed=True)
    methods = {}
    if not args.no_network:
        if map_completion is not None and args.method is None:
            methods["network"] = map_completion  # the same model: loaded once
        else:
            methods["network"] = completion_method("network", args.checkpoint)
    baselines = [] if args.baselines.strip().lower() == "none" else [
        b.strip().lower() for b in args.baselines.split(",") if b.strip()]
    for name in baselines:
        methods[name] = completion_method(name)
    results = evaluate_real(sequence, map_config, args.out, methods, map_completion=map_completion, config=config,
                            resume=args.resume, progress=not args.no_progress)
    written = write_real_report(args.out, results)
    print_real_tables(results)
    print(f"report: {written['html']} and {written['markdown']}; numbers in {args.out}/results.json")
    return 0
