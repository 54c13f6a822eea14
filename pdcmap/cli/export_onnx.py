"""``pdcmap export-onnx --out FILE.onnx``: export the pipeline or completion network."""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import FILE, add_checkpoint_option, declare_outputs, integer, size_type

#: The ONNX opsets torch's TorchScript exporter (``dynamo=False``) writes.
OPSETS = (7, 20)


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
    p.add_argument("--frame-size", type=size_type("320x240", minimum=16), default=(320, 240), metavar="WxH",
                   help="frame size the graph is made for (default 320x240)")
    p.add_argument("--opset", type=integer(*OPSETS), default=17,
                   help=f"ONNX opset, {OPSETS[0]} to {OPSETS[1]} (default 17)")
    declare_outputs(p, out=("--out", FILE))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.export import export_onnx

    path = export_onnx(args.out, args.checkpoint, args.what, tuple(args.frame_size), args.opset)
    print(f"wrote {path}")
    return 0
