"""``pdcmap synth``: generate a synthetic RGB-D sequence with ground truth."""

from __future__ import annotations

import argparse
from dataclasses import replace

from pdcmap.cli._common_args import FOLDER, add_progress_option, declare_outputs, frame_count, seed_int, size_type
from pdcmap.data.synth import DEFAULT_STYLE, STYLES

#: ``"640x480"`` -> ``(640, 480)``, each side at least 8 pixels.
parse_size = size_type("640x480", minimum=8)

# Every style's families and trajectory modes (each style accepts only its own; see run()).
_ALL_FAMILIES = tuple(dict.fromkeys(f for st in STYLES.values() for f in st.families))
_ALL_MODES = tuple(dict.fromkeys(m for st in STYLES.values() for m in st.modes))


def add_parser(subparsers) -> argparse.ArgumentParser:
    families = "; ".join(f"{name}: {', '.join(st.families)}" for name, st in STYLES.items())
    modes = "; ".join(f"{name}: {', '.join(st.modes)}" for name, st in STYLES.items())
    p = subparsers.add_parser(
        "synth",
        help="generate a synthetic indoor RGB-D sequence with ground truth",
        description="Generate a procedural indoor scene, walk a camera through it and write the "
                    "rendered frames (degraded sensor depth plus ground-truth depth, normals, "
                    "boundaries, materials, hole causes), the scene mesh and the settings in the "
                    "pdcmap folder layout. --style heldout builds scenes, materials and camera paths by "
                    "other rules than the training generator, for measuring generalisation only.",
    )
    p.add_argument("--style", choices=list(STYLES), default=DEFAULT_STYLE,
                   help=f"scene style (default {DEFAULT_STYLE}: the generator the network is trained on; "
                        "heldout: an independent style, never for training or model selection)")
    p.add_argument("--scene", required=True, choices=_ALL_FAMILIES, metavar="FAMILY",
                   help=f"scene family of the style ({families})")
    p.add_argument("--seed", type=seed_int, default=0, help="scene / trajectory / noise seed")
    p.add_argument("--frames", type=frame_count, default=300, help="number of frames (default 300, 10 s at 30 Hz)")
    p.add_argument("--size", type=parse_size, default=(640, 480), help="image size WxH (default 640x480)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--mode", choices=_ALL_MODES, default=None,
                   help=f"camera carrier of the style ({modes}; default: from the config, "
                        "'auto' = chosen by the seed)")
    p.add_argument("--config", default=None,
                   help="YAML file with SynthConfig settings (its scene and trajectory sections are the "
                        "training style's)")
    p.add_argument("--overwrite", action="store_true", help="replace a sequence already in --out")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FOLDER))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.config import load_yaml
    from pdcmap.data.synth import SynthConfig, get_style, write_synthetic_sequence
    from pdcmap.errors import ConfigError

    style = get_style(args.style)
    if args.scene not in style.families:
        raise ConfigError(f"--scene {args.scene} is not a family of the {style.name} style; "
                          f"choose one of {', '.join(style.families)}")
    if args.mode is not None and args.mode not in style.modes:
        raise ConfigError(f"--mode {args.mode} is not a camera mode of the {style.name} style; "
                          f"choose one of {', '.join(style.modes)}")
    cfg = load_yaml(SynthConfig, args.config) if args.config else SynthConfig()
    cfg = replace(cfg, width=args.size[0], height=args.size[1])
    if args.mode is not None:
        if style.name == DEFAULT_STYLE:
            cfg = replace(cfg, trajectory=replace(cfg.trajectory, mode=args.mode))
        else:
            style = style.with_mode(args.mode)
    out = write_synthetic_sequence(args.out, args.scene, args.seed, args.frames, cfg,
                                   progress=not args.no_progress, overwrite=args.overwrite, style=style)
    label = args.scene if style.name == DEFAULT_STYLE else f"{args.scene} ({style.name} style)"
    print(f"wrote {args.frames} frames of {label} (seed {args.seed}, {cfg.width}x{cfg.height}) to {out}")
    return 0
