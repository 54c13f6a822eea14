"""``pdcmap info DIR``: what a sequence holds (any supported layout)."""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from pdcmap.cli._common_args import non_negative_real, positive_int


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "info",
        help="summarise a sequence (frames, intrinsics, valid depth, depth range, trajectory, hole causes)",
        description="Summarise an RGB-D sequence: a pdcmap layout, TUM RGB-D folder, InteriorNet "
                    "scene, Matterport3D depth-completion data or ROS 1/2 bag.",
    )
    p.add_argument("path", metavar="DIR", help="sequence folder or bag")
    p.add_argument("--kind", choices=["layout", "tum", "rosbag", "interiornet", "matterport"],
                   help="force a reader instead of autodetecting")
    p.add_argument("--stride", type=positive_int, default=1, help="read every N-th frame for the statistics")
    p.add_argument("--max-frames", type=positive_int, default=None, help="read at most this many frames")
    p.add_argument("--tolerance", type=non_negative_real, default=None,
                   help="seconds for associating colour/depth/poses (default 0.02)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.data.open import open_sequence
    from pdcmap.data.summary import summarize

    kwargs = {}
    if args.tolerance is not None:
        kwargs["tolerance"] = args.tolerance
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seq = open_sequence(args.path, kind=args.kind, **kwargs)
        summary = summarize(seq, stride=args.stride, max_frames=args.max_frames, progress=args.progress)
    seen = set()
    for w in caught:
        text = str(w.message)
        if text not in seen:
            seen.add(text)
            print(f"pdcmap info: warning: {text}", file=sys.stderr)
    completion = _completion_of(args.path)
    if args.json:
        print(json.dumps({**summary.to_dict(), **({"completion": completion} if completion else {})}, indent=2))
    else:
        print(summary.format())
        if completion:
            print(_format_completion(completion))
    return 0


def _completion_of(path: str) -> dict | None:
    """What a ``pdcmap complete`` folder holds beyond its frames, or None for another sequence."""
    from pdcmap.completion.completed_io import describe_completion, is_completion

    return describe_completion(path) if is_completion(path) else None


def _format_completion(c: dict) -> str:
    parts = [f"{c['method']} (checkpoint {c['checkpoint']})" if c["checkpoint"] else str(c["method"]),
             f"{c['frames']} frames" + ("" if c["finished"] else ", unfinished")]
    if c["calibrated"]:
        parts.append("calibrated sigma")
    if c["lower_bound_q"] is not None:
        parts.append(f"lower bound at q = {c['lower_bound_q']:g}")
    parts.append(f"beyond-range probability of classifier {c['beyond_range_classifier']}"
                 if c["beyond_range_classifier"] else "no beyond-range probability (maps run the classifier)")
    return f"{'completion':<16}" + "; ".join(parts)
