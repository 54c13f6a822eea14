"""``pdcmap complete SEQ --out DIR``: complete the depth of every frame of a sequence."""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import FOLDER, add_checkpoint_option, add_progress_option, declare_outputs, positive_int


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "complete",
        help="complete depth (and predict its sigma) for every frame of a sequence",
        description="Run depth completion (normals -> boundaries -> completion network, or a classical "
                    "baseline) on every frame of any readable sequence. Writes completed depth and sigma "
                    "as uint16 PNG (scale 5000, or the source's scale if smaller) with depth_completed.txt "
                    "and sigma.txt index files, plus a copy of the source frames, so that DIR is again a "
                    "readable sequence. An interrupted run resumes where it stopped.",
    )
    p.add_argument("sequence", metavar="SEQ", help="sequence folder or bag (any supported layout)")
    p.add_argument("--out", required=True, metavar="DIR", help="completion folder to write")
    add_checkpoint_option(p)
    p.add_argument("--method", default="network", metavar="NAME",
                   help="'network' (default) or a classical baseline: ipbasic, telea")
    p.add_argument("--batch-size", type=positive_int, default=4, metavar="N",
                   help="frames per network call (default 4)")
    p.add_argument("--kind", default=None, choices=["layout", "tum", "rosbag", "interiornet", "matterport"],
                   help="force a reader instead of autodetecting")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier completion in DIR")
    p.add_argument("--no-copy", action="store_true",
                   help="do not copy the source frames into DIR (it then refers to SEQ by path)")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FOLDER))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pdcmap.completion.completed_io import complete_sequence
    from pdcmap.completion.sources import completion_method
    from pdcmap.data.open import open_sequence

    source = completion_method(args.method.strip().lower(), args.checkpoint)
    sequence = open_sequence(args.sequence, kind=args.kind)
    summary = complete_sequence(
        sequence, source.completer, args.out,
        info={"method": source.method, "checkpoint": source.checkpoint},
        batch_size=args.batch_size, overwrite=args.overwrite, copy_source=not args.no_copy,
        progress=not args.no_progress,
    )
    per_frame = (f", {1000 * summary.seconds_per_frame:.0f} ms per frame"
                 if summary.n_computed else "")
    earlier = []
    if summary.n_resumed:
        earlier.append(f"{summary.n_resumed} kept from an earlier run")
    if summary.redone:
        why = ", ".join(f"{reason}: {n}" for reason, n in sorted(summary.redone.items()))
        earlier.append(f"{sum(summary.redone.values())} redone ({why})")
    resumed = f" ({'; '.join(earlier)})" if earlier else ""
    print(f"completed {summary.n_frames} frames with {source.method}{resumed} into {summary.out_dir}"
          f" in {summary.seconds:.1f} s{per_frame}")
    return 0
