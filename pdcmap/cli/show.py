"""``pdcmap show DIR --frame K --out panel.png``: one frame's images side by side."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from pdcmap.cli._common_args import FILE, declare_outputs, integer, positive_int, positive_real
from pdcmap.errors import DataError

#: Panels at more dots per inch than this take gigabytes (a panel is about 14 x 7 inches).
MAX_DPI = 1000

if TYPE_CHECKING:  # the library is imported where it is used (see pdcmap.cli)
    from pdcmap.completion.completed_io import CompletionSequence
    from pdcmap.data.frame import Sequence


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "show",
        help="draw one frame as a panel (RGB, raw and ground-truth depth, normals, boundaries)",
        description="Draw one frame of a sequence as a panel (PNG or JPEG): RGB, raw depth, ground-truth depth, "
                    "normals, boundaries and hole causes (as far as the sequence has them), depth "
                    "colour-mapped with a scale bar in metres. For a folder written by `pdcmap complete` "
                    "the panel shows the completion: raw, completed and ground-truth depth, sigma, "
                    "|error| and |error| / sigma.",
    )
    p.add_argument("path", metavar="DIR", help="sequence folder (any supported layout) or completion folder")
    p.add_argument("--frame", type=integer(), default=0,
                   help="frame index (negative counts from the end; checked against the sequence)")
    p.add_argument("--out", default="panel.png",
                   help="output image, PNG or JPEG by its suffix (.png, .jpg, .jpeg; default panel.png)")
    p.add_argument("--kind", choices=["layout", "tum", "rosbag", "interiornet", "matterport"],
                   help="force a reader instead of autodetecting")
    p.add_argument("--max-depth", type=positive_real, default=None, help="upper end of the depth colour scale (m)")
    p.add_argument("--cols", type=positive_int, default=None, help="tiles per row")
    p.add_argument("--dpi", type=integer(at_least=1, at_most=MAX_DPI), default=100,
                   help="resolution in dots per inch (default 100)")
    p.add_argument("--method", default=None, metavar="NAME",
                   help="complete the frame on the fly and draw the completion panel: 'network' or a "
                        "baseline (ipbasic, telea)")
    p.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="network checkpoint for the on-the-fly completion (implies --method network)")
    declare_outputs(p, out=("--out", FILE))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.data.visualize import draw_panel, frame_tiles
    from pdcmap.io_utils import figure_format

    figure_format(args.out)  # an unknown suffix fails before any work
    path = Path(args.path)
    if not path.exists():
        raise DataError(path, "no such file or folder")
    completion = _completion_sequence(path)
    seq = completion if completion is not None else _open(path, args.kind)
    n = len(seq)
    k = args.frame + n if args.frame < 0 else args.frame
    if not 0 <= k < n:
        raise DataError(path, f"frame {args.frame} out of range: the sequence has {n} frames")
    frame = seq[k]
    title = f"{sequence_label(seq, path)}  frame {k} / {n}  t = {frame.timestamp:.3f} s"
    if completion is None and (args.method or args.checkpoint):
        from pdcmap.completion.sources import completion_method

        method = (args.method or "network").strip().lower()
        depth, sigma = completion_method(method, args.checkpoint).complete(k, frame)
        frame.extras.update(depth_completed=depth, sigma=sigma)
        completion, title = seq, f"{title}  ({method})"
    if completion is not None:
        from pdcmap.completion.panel import completion_panel

        completion_panel(frame.rgb, frame.depth, frame.extras["depth_completed"], frame.depth_gt,
                         frame.extras["sigma"], title=title, path=args.out, dpi=args.dpi)
    else:
        draw_panel(frame_tiles(frame, vmax=args.max_depth), path=args.out, title=title, ncols=args.cols,
                   dpi=args.dpi)
    print(f"wrote {args.out}")
    return 0


def sequence_label(seq: Sequence, path: Path) -> str:
    """What a panel title calls the sequence.

    A plain sequence is named by itself. A completion folder is named after the
    sequence it completes and the method that completed it (read from its
    ``completion.yaml``), e.g. ``"rgbd_dataset_freiburg3_teddy (network: default)"``,
    rather than after the output folder (often just ``completion``).

    Parameters
    ----------
    seq : Sequence
        The opened sequence or completion folder.
    path : Path
        The path it was opened from (fallback name).

    Returns
    -------
    str
    """
    from pdcmap.completion.completed_io import FORMAT

    name = str(seq.name or path.name)
    meta = seq.meta
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        return name
    source = meta.get("source")
    if source:
        name = Path(str(source).rstrip("/\\")).name or name
    method = meta.get("method")
    if method:
        checkpoint = meta.get("checkpoint")
        detail = f"{method}: {Path(str(checkpoint)).name}" if method == "network" and checkpoint else method
        name += f" ({detail})"
    return name


def _open(path: Path, kind: str | None) -> Sequence:
    from pdcmap.data.open import open_sequence

    return open_sequence(path, kind=kind)


def _completion_sequence(path: Path) -> CompletionSequence | None:
    """The completion folder at ``path`` as a sequence, or None if it is not one."""
    from pdcmap.completion.completed_io import is_completion, read_completion

    return read_completion(path) if is_completion(path) else None
