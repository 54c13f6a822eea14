"""Command-line options shared by ``pdcmap map``, ``evaluate``, ``discover`` and ``view``."""

from __future__ import annotations

import argparse


def add_map_options(parser: argparse.ArgumentParser, default_preset: str = "interiornet") -> None:
    """Map grid and sensor preset options."""
    g = parser.add_argument_group("map")
    g.add_argument("--preset", choices=("interiornet", "tum"), default=default_preset,
                   help="the paper's sensor model for synthetic (interiornet) or TUM data "
                        f"(default {default_preset})")
    g.add_argument("--voxel-size", type=float, default=None, metavar="M",
                   help="finest voxel edge in metres (default 0.0146, the paper's)")
    g.add_argument("--map-size", type=float, default=None, metavar="M",
                   help="edge of the map cube in metres (default 15)")
    g.add_argument("--origin", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="world min corner of the cube (default: centred on the scene)")


def add_completion_options(parser: argparse.ArgumentParser) -> None:
    """Where completions come from (one of three; default the shipped model)."""
    g = parser.add_argument_group("completion (for C, RC-quadratic and RC)")
    g.add_argument("--completion", default=None, metavar="DIR",
                   help="read the output of a prior `pdcmap complete` run")
    g.add_argument("--checkpoint", default=None, metavar="PT",
                   help="complete on the fly with this model (default: the shipped model)")
    g.add_argument("--method", default=None, choices=("ipbasic", "telea"),
                   help="complete with a classical baseline instead of a network")


def add_fusion_options(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("fusion")
    g.add_argument("--free-only-factor", type=float, default=2.0, metavar="F",
                   help="completed pixels with network sigma > F x quadratic sigma are free space "
                        "only (default 2; 0 disables)")
    g.add_argument("--free-only-margin", type=float, default=1.0, metavar="K",
                   help="integrate free-space-only pixels only up to K sigma in front of the "
                        "completed depth (default 1; 0 = the paper's rule)")
    g.add_argument("--no-stop-at-surfaces", dest="stop_at_surfaces", action="store_false",
                   help="let free-space-only rays carve through surfaces the map already holds "
                        "(the paper's behaviour; by default they stop in front of them)")


def add_mapping_options(parser: argparse.ArgumentParser, default_preset: str = "interiornet") -> None:
    """The map, completion and fusion option groups together."""
    add_map_options(parser, default_preset)
    add_completion_options(parser)
    add_fusion_options(parser)


def add_single_strategy_arguments(parser: argparse.ArgumentParser) -> None:
    """The sequence to map and its one fusion strategy (``pdcmap map`` and ``view``)."""
    parser.add_argument("sequence", help="sequence folder (pdcmap layout, TUM, ...) or bag")
    parser.add_argument("--strategy", default="RC", help="R, C, RC-quadratic, RC-maxdepth or RC (default RC)")


def single_strategy_inputs(args: argparse.Namespace):
    """(strategy, sequence, map config, completion source) from :func:`add_single_strategy_arguments`."""
    from pdcmap.data.open import open_sequence
    from pdcmap.evaluation.fusion import check_strategy

    strategy = check_strategy(args.strategy)
    sequence = open_sequence(args.sequence)
    return strategy, sequence, map_config_from_args(args, sequence), completion_from_args(args, [strategy])


def map_config_from_args(args: argparse.Namespace, sequence):
    from pdcmap.evaluation.runner import build_map_config

    return build_map_config(sequence, preset=args.preset, voxel_size=args.voxel_size,
                            map_size=args.map_size, origin=args.origin)


def fusion_config_from_args(args: argparse.Namespace):
    from pdcmap.evaluation.fusion import FusionConfig

    factor = args.free_only_factor
    return FusionConfig(free_only_factor=float("inf") if factor <= 0 else factor,
                        free_only_margin_sigmas=args.free_only_margin,
                        stop_at_known_surfaces=getattr(args, "stop_at_surfaces", True))


def completion_from_args(args: argparse.Namespace, strategies: list[str]):
    from pdcmap.evaluation.fusion import NEEDS_COMPLETION
    from pdcmap.evaluation.runner import completion_source

    needed = any(s in NEEDS_COMPLETION for s in strategies)
    if not needed:
        return None
    return completion_source(args.completion, args.checkpoint, args.method, needed=True)
