"""``pdcmap view SEQ [--save FILE.rrd]``: watch a map grow in rerun.

Logs the camera frustum, RGB, raw and completed depth, the network sigma, the map's
occupied voxels and a free-space slice as the map grows. Needs the optional extra
``view`` (``pip install 'pdcmap[view]'``). With ``--save`` the recording goes to a file
(replay it with ``rerun FILE.rrd``); otherwise a viewer is spawned.
"""

from __future__ import annotations

import argparse

from pdcmap.cli._mapping_args import (
    add_completion_options,
    add_fusion_options,
    add_map_options,
    completion_from_args,
    fusion_config_from_args,
    map_config_from_args,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("view", help="live or recorded 3D view of mapping (rerun)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sequence", help="sequence folder")
    p.add_argument("--strategy", default="RC", help="fusion strategy (default RC)")
    p.add_argument("--save", default=None, metavar="FILE.rrd", help="write a recording instead of spawning a viewer")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="only the first N frames")
    p.add_argument("--map-every", type=int, default=5, metavar="N",
                   help="log occupied voxels and the free-space slice every N frames (default 5)")
    p.add_argument("--section-axis", choices=("x", "y", "z"), default="z")
    p.add_argument("--section-value", type=float, default=None, metavar="M")
    p.add_argument("--no-progress", action="store_true")
    add_map_options(p)
    add_completion_options(p)
    add_fusion_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pdcmap.data.open import open_sequence
    from pdcmap.evaluation.fusion import check_strategy
    from pdcmap.evaluation.view import import_rerun, view_sequence

    import_rerun()  # fail early with the install hint
    strategy = check_strategy(args.strategy)
    sequence = open_sequence(args.sequence)
    config = map_config_from_args(args, sequence)
    completion = completion_from_args(args, [strategy])
    view_sequence(sequence, config, strategy=strategy, completion=completion,
                  fusion=fusion_config_from_args(args), save=args.save, spawn=args.save is None,
                  map_every=args.map_every, section_axis=args.section_axis,
                  section_value=args.section_value, max_frames=args.frames,
                  progress=not args.no_progress)
    if args.save:
        print(f"wrote {args.save} (replay with: rerun {args.save})")
    return 0
