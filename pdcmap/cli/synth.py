"""``pdcmap synth``: generate a synthetic RGB-D sequence with ground truth."""

from __future__ import annotations

import argparse
from dataclasses import replace

from pdcmap.cli._common_args import FOLDER, add_progress_option, declare_outputs, frame_count, seed_int, size_type
from pdcmap.data.scenes import SCENE_FAMILIES

#: ``"640x480"`` -> ``(640, 480)``, each side at least 8 pixels.
parse_size = size_type("640x480", minimum=8)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "synth",
        help="generate a synthetic indoor RGB-D sequence with ground truth",
        description="Generate a procedural indoor scene, walk a camera through it and write the "
                    "rendered frames (degraded sensor depth plus ground-truth depth, normals, "
                    "boundaries, materials, hole causes), the scene mesh and the settings in the "
                    "pdcmap folder layout.",
    )
    p.add_argument("--scene", required=True, choices=SCENE_FAMILIES, help="scene family")
    p.add_argument("--seed", type=seed_int, default=0, help="scene / trajectory / noise seed")
    p.add_argument("--frames", type=frame_count, default=300, help="number of frames (default 300, 10 s at 30 Hz)")
    p.add_argument("--size", type=parse_size, default=(640, 480), help="image size WxH (default 640x480)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--mode", choices=["auto", "robot", "handheld"], default=None,
                   help="camera carrier (default: from the config, 'auto' = chosen by the seed)")
    p.add_argument("--config", default=None, help="YAML file with SynthConfig settings")
    p.add_argument("--overwrite", action="store_true", help="replace a sequence already in --out")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FOLDER))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.config import load_yaml
    from pdcmap.data.synth import SynthConfig, write_synthetic_sequence

    cfg = load_yaml(SynthConfig, args.config) if args.config else SynthConfig()
    cfg = replace(cfg, width=args.size[0], height=args.size[1])
    if args.mode is not None:
        cfg = replace(cfg, trajectory=replace(cfg.trajectory, mode=args.mode))
    out = write_synthetic_sequence(args.out, args.scene, args.seed, args.frames, cfg,
                                   progress=not args.no_progress, overwrite=args.overwrite)
    print(f"wrote {args.frames} frames of {args.scene} (seed {args.seed}, {cfg.width}x{cfg.height}) to {out}")
    return 0
