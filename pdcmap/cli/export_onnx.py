"""``pdcmap export-onnx --out FILE.onnx``: export the pipeline or completion network."""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import add_checkpoint_option, split_size
from pdcmap.errors import ConfigError


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "export-onnx",
        help="export the completion pipeline (or network) to ONNX",
        description="Export normals -> boundaries -> completion (or the completion network alone) to "
                    "ONNX at the network resolution of a given frame size, with a dynamic batch size. "
                    "Inputs: rgb (B,3,H,W) in [0,1] and depth (B,1,H,W) in metres (pipeline), or the "
                    "10-channel completion input.",
    )
    p.add_argument("--out", required=True, metavar="FILE.onnx", help="ONNX file to write")
    add_checkpoint_option(p)
    p.add_argument("--what", choices=("pipeline", "completion"), default="pipeline",
                   help="the full pipeline (default) or the completion network only")
    p.add_argument("--frame-size", default="320x240", metavar="WxH",
                   help="frame size the graph is made for (default 320x240)")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.export import export_onnx

    try:
        w, h = split_size(args.frame_size)
    except ValueError:
        raise ConfigError(f"--frame-size must look like 320x240, got {args.frame_size!r}") from None
    path = export_onnx(args.out, args.checkpoint, args.what, (w, h), args.opset)
    print(f"wrote {path}")
    return 0
