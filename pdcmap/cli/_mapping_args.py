"""Command-line options and set-up shared by ``pdcmap map``, ``evaluate``, ``discover`` and ``view``.

The option groups (map grid, completion source, fusion; the evaluation options of
``evaluate`` and ``discover``) and the functions that turn the parsed options into the
library's inputs: the sequence, the map configuration, the completion source and the
fusion and evaluation settings. The library is imported in those functions, not at the
top (see :mod:`pdcmap.cli`).
"""

from __future__ import annotations

import argparse
import warnings
from typing import TYPE_CHECKING

from pdcmap.cli._common_args import (FOLDER, add_progress_option, declare_outputs, finite_real, frame_range,
                                     frames_view, non_negative_int, non_negative_real, positive_int, positive_real)
from pdcmap.errors import ConfigError, ConfigWarning

if TYPE_CHECKING:  # the library is imported where it is used (see pdcmap.cli)
    from pdcmap.completion.sources import CompletionSource
    from pdcmap.data.frame import Sequence
    from pdcmap.evaluation.fusion import FusionConfig
    from pdcmap.evaluation.protocol import EvaluationConfig
    from pdcmap.mapping import MapConfig


def add_map_options(parser: argparse.ArgumentParser, default_preset: str = "interiornet") -> None:
    """Map grid and sensor preset options."""
    g = parser.add_argument_group("map")
    g.add_argument("--preset", choices=("interiornet", "tum"), default=default_preset,
                   help="the paper's sensor model for synthetic (interiornet) or TUM data "
                        f"(default {default_preset})")
    g.add_argument("--voxel-size", type=positive_real, default=None, metavar="M",
                   help="finest voxel edge in metres (default 0.0146, the paper's)")
    g.add_argument("--map-size", type=positive_real, default=None, metavar="M",
                   help="edge of the map cube in metres (default 15)")
    g.add_argument("--origin", type=finite_real, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="world min corner of the cube (default: centred on the scene)")


def add_completion_options(parser: argparse.ArgumentParser) -> None:
    """Where completions come from (one of three; default the shipped model)."""
    g = parser.add_argument_group("completion (for C, RC-quadratic and RC)")
    g.add_argument("--completion", default=None, metavar="DIR",
                   help="read the output of a prior `pdcmap complete` run")
    g.add_argument("--checkpoint", default=None, metavar="PT",
                   help="complete on the fly with this model (default: the shipped model)")
    g.add_argument("--method", default=None, choices=("geometry", "hybrid", "ipbasic", "nearest", "telea"),
                   help="complete with the geometry method, the hybrid (geometry and the shipped network "
                        "per pixel) or a classical baseline instead of a network")


def add_fusion_options(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("fusion")
    g.add_argument("--free-only-factor", type=non_negative_real, default=2.0, metavar="F",
                   help="completed pixels with network sigma > F x quadratic sigma are free space "
                        "only (default 2; 0 disables)")
    g.add_argument("--free-only-margin", type=non_negative_real, default=1.0, metavar="K",
                   help="integrate free-space-only pixels only up to K sigma in front of the "
                        "completed depth (default 1; 0 = none; the paper rule has none)")
    g.add_argument("--fusion-rule", choices=("paper", "margin", "bounded"), default="bounded",
                   help="how completed (free-space-only) evidence is fused: paper = every view summed, no "
                        "margin; margin = summed, up to --free-only-margin sigma; bounded = at most "
                        "--free-only-cap updates per voxel, the sensor overriding, with --free-only-margin "
                        "(default)")
    g.add_argument("--free-only-cap", type=positive_int, default=6, metavar="N",
                   help="bounded rule: free-space-only updates a voxel takes at most (1..14, default 6)")
    g.add_argument("--no-stop-at-surfaces", dest="stop_at_surfaces", action="store_false",
                   help="let free-space-only rays carve through surfaces the map already holds "
                        "(the paper's behaviour; by default they stop in front of them)")
    g.add_argument("--no-range-floor", dest="range_floor", action="store_false",
                   help="do not carve hole pixels that the beyond-range classifier calls far to the "
                        "sensor's range (by default they are, where the map has seen their first "
                        "--near-range metres empty; bounded rule only)")
    g.add_argument("--near-range", type=positive_real, default=0.8, metavar="M",
                   help="the sensor's minimum range (m) that the range floor checks (default 0.8)")
    g.add_argument("--range-classifier", default="default", metavar="PT",
                   help="the beyond-range classifier of the range floor (`pdcmap train-range`; default: "
                        "the shipped model's), on the shipped model")


def add_mapping_options(parser: argparse.ArgumentParser, default_preset: str = "interiornet") -> None:
    """The map, completion and fusion option groups together."""
    add_map_options(parser, default_preset)
    add_completion_options(parser)
    add_fusion_options(parser)


def add_single_strategy_arguments(parser: argparse.ArgumentParser) -> None:
    """The sequence to map and its one fusion strategy (``pdcmap map`` and ``view``)."""
    parser.add_argument("sequence", help="sequence folder (pdcmap layout, TUM, ...) or bag")
    parser.add_argument("--strategy", default="RC", help="R, C, RC-quadratic, RC-maxdepth or RC (default RC)")


def add_evaluation_options(parser: argparse.ArgumentParser, default_strategies: str) -> None:
    """The sequence, strategies, output, curve, checkpoint and cross-section options of
    ``pdcmap evaluate`` and ``discover``."""
    p = parser
    p.add_argument("sequence", help="sequence folder")
    p.add_argument("--strategies", default=default_strategies,
                   help=f"comma-separated fusion strategies (default {default_strategies})")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--curve-every", type=positive_int, default=1, metavar="N",
                   help="measure the curves every N frames (default 1: every frame; the volumes are kept "
                        "up to date as the maps change, so this costs a few %% of the mapping)")
    p.add_argument("--every", type=non_negative_int, default=50, metavar="N", help="checkpoint every N frames")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    p.add_argument("--frames", type=frame_range, default=None, metavar="N|A:B",
                   help="use only the first N frames, or frames A to B-1 (0-based; 'A:' to the end)")
    p.add_argument("--section-axis", choices=("x", "y", "z"), default="z")
    p.add_argument("--section-value", type=finite_real, default=None, metavar="M",
                   help="cross-section position (default: mean camera position on that axis)")
    p.add_argument("--section-frame", type=non_negative_int, default=None, metavar="K",
                   help="take the cross-sections after frame K (0-based; default the last)")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FOLDER))


def single_strategy_inputs(args: argparse.Namespace) -> tuple[str, Sequence, MapConfig, CompletionSource | None]:
    """(strategy, sequence, map config, completion source) from :func:`add_single_strategy_arguments`."""
    from pdcmap.data.open import open_sequence
    from pdcmap.evaluation.fusion import check_strategy

    strategy = check_strategy(args.strategy)
    sequence = open_sequence(args.sequence)
    return strategy, sequence, map_config_from_args(args, sequence), completion_from_args(args, [strategy])


def open_for_evaluation(args: argparse.Namespace) -> Sequence:
    """The sequence of :func:`add_evaluation_options` (its ``--frames``: the first N, or
    frames A to B - 1)."""
    from pdcmap.data.open import open_sequence

    return frames_view(open_sequence(args.sequence), args.frames)


def evaluation_config(args: argparse.Namespace) -> EvaluationConfig:
    """The :class:`~pdcmap.evaluation.protocol.EvaluationConfig` of ``evaluate`` / ``discover``."""
    from pdcmap.evaluation.fusion import parse_strategies
    from pdcmap.evaluation.protocol import EvaluationConfig

    return EvaluationConfig(strategies=parse_strategies(args.strategies), curve_every=args.curve_every,
                            save_every=args.every, mesh_samples=getattr(args, "mesh_samples", 100_000),
                            seed=getattr(args, "seed", 0), section_axis=args.section_axis,
                            section_value=args.section_value, section_frame=args.section_frame,
                            fusion=fusion_config_from_args(args))


def map_config_from_args(args: argparse.Namespace, sequence: Sequence) -> MapConfig:
    """The map configuration of :func:`add_map_options`, centred on ``sequence``.

    Warns (:class:`~pdcmap.errors.ConfigWarning`) when the cube is more than twice the
    ``--map-size`` asked for: the map has at least 16 voxels on a side, so a map size
    below 16 voxel sizes gives a larger cube than asked for.
    """
    from pdcmap.evaluation.map_setup import build_map_config

    config = build_map_config(sequence, preset=args.preset, voxel_size=args.voxel_size,
                              map_size=args.map_size, origin=args.origin)
    if config.cube_size > 2 * config.map_size:
        warnings.warn(f"the map cube is {config.cube_size:g} m on a side, not {config.map_size:g} m (--map-size): "
                      f"a map has at least {config.size_voxels} voxels of {config.voxel_size:g} m (--voxel-size) "
                      "on a side", ConfigWarning, stacklevel=2)
    return config


def warn_if_empty(strategy: str, free_m3: float, occupied_m3: float, frames: int, config: MapConfig) -> None:
    """Warn (:class:`~pdcmap.errors.ConfigWarning`) when the ``strategy`` map holds
    neither free nor occupied space after ``frames`` frames: the settings, not the
    data, are then most likely wrong."""
    if free_m3 > 0 or occupied_m3 > 0:
        return
    warnings.warn(f"the {strategy} map is empty after {frames} frames (no free and no occupied space): "
                  f"are voxels of {config.voxel_size:g} m (--voxel-size) too coarse for the scene, or is the "
                  f"{config.cube_size:g} m map cube (--origin, --map-size) away from the cameras?",
                  ConfigWarning, stacklevel=2)


def fusion_config_from_args(args: argparse.Namespace) -> FusionConfig:
    """The fusion settings of :func:`add_fusion_options`."""
    from pdcmap.evaluation.fusion import FusionConfig

    # 0 (off) stays 0: FusionConfig reads any factor <= 0 as off, and results.json
    # then holds a number (inf would be written as the string "inf").
    return FusionConfig(free_only_factor=args.free_only_factor,
                        rule=getattr(args, "fusion_rule", "bounded"),
                        free_only_cap=getattr(args, "free_only_cap", 6),
                        free_only_margin_sigmas=args.free_only_margin,
                        stop_at_known_surfaces=getattr(args, "stop_at_surfaces", True),
                        range_floor=getattr(args, "range_floor", True),
                        near_range_m=getattr(args, "near_range", 0.8),
                        range_classifier=getattr(args, "range_classifier", "default"))


def completion_from_args(args: argparse.Namespace, strategies: list[str]) -> CompletionSource | None:
    """The completion source of :func:`add_completion_options` (the shipped model when none
    is given), or None when no strategy in ``strategies`` needs one.

    ``--completion``, ``--checkpoint`` and ``--method`` exclude each other here: the
    method choices are the baselines, so a checkpoint beside one contradicts it.
    """
    from pdcmap.completion.sources import ONE_SOURCE_ONLY, completion_source
    from pdcmap.evaluation.fusion import NEEDS_COMPLETION

    if not any(s in NEEDS_COMPLETION for s in strategies):
        return None
    if sum(x is not None for x in (args.completion, args.checkpoint, args.method)) > 1:
        raise ConfigError(ONE_SOURCE_ONLY)
    return completion_source(args.completion, args.checkpoint, args.method, needed=True)
