"""``pdcmap view SEQ [--save FILE.rrd]``: watch a map grow in rerun.

Logs the camera frustum, RGB, raw and completed depth, the network sigma, the map's
occupied voxels and a free-space slice as the map grows. Needs the optional extra
``view`` (``pip install 'pdcmap[view]'``). With ``--save`` the recording goes to a file
(replay it with ``rerun FILE.rrd``); otherwise a viewer is spawned.
"""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import FILE, add_progress_option, declare_outputs, finite_real, positive_int
from pdcmap.cli._mapping_args import (add_mapping_options, add_single_strategy_arguments, fusion_config_from_args,
                                      single_strategy_inputs)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("view", help="live or recorded 3D view of mapping (rerun)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_single_strategy_arguments(p)
    p.add_argument("--save", default=None, metavar="FILE.rrd", help="write a recording instead of spawning a viewer")
    p.add_argument("--frames", type=positive_int, default=None, metavar="N", help="only the first N frames")
    p.add_argument("--map-every", type=positive_int, default=5, metavar="N",
                   help="log occupied voxels and the free-space slice every N frames (default 5)")
    p.add_argument("--section-axis", choices=("x", "y", "z"), default="z")
    p.add_argument("--section-value", type=finite_real, default=None, metavar="M")
    add_progress_option(p)
    add_mapping_options(p)
    declare_outputs(p, save=("--save", FILE))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pdcmap.evaluation.view import import_rerun, view_sequence

    import_rerun()  # fail early with the install hint
    strategy, sequence, config, completion = single_strategy_inputs(args)
    view_sequence(sequence, config, strategy=strategy, completion=completion,
                  fusion=fusion_config_from_args(args), save=args.save, spawn=args.save is None,
                  map_every=args.map_every, section_axis=args.section_axis,
                  section_value=args.section_value, max_frames=args.frames,
                  progress=not args.no_progress)
    if args.save:
        print(f"wrote {args.save} (replay with: rerun {args.save})")
    return 0
