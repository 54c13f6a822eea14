"""``pdcmap complete SEQ --out DIR``: complete the depth of every frame of a sequence."""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import (FOLDER, add_checkpoint_option, add_progress_option, declare_outputs,
                                     positive_int, real)
from pdcmap.errors import ConfigError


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
                   help="'network' (default), 'geometry' (room planes and a normal-guided solve, no learning), "
                        "'hybrid' (geometry where measurements support it, the network elsewhere; "
                        "--checkpoint gives its network) or a classical baseline: ipbasic, nearest, telea")
    p.add_argument("--batch-size", type=positive_int, default=4, metavar="N",
                   help="frames per network call (default 4)")
    p.add_argument("--kind", default=None, choices=["layout", "tum", "rosbag", "interiornet", "matterport"],
                   help="force a reader instead of autodetecting")
    p.add_argument("--uncalibrated", action="store_true",
                   help="write the network's own sigma even if the checkpoint carries a calibration "
                        "(`pdcmap calibrate`)")
    p.add_argument("--calibration", default=None, metavar="FILE",
                   help="apply this sigma calibration file (`pdcmap calibrate --out FILE.json`); 'default': "
                        "the shipped model's (pdcmap/models/default.calibration.json, opt-in: see the model card)")
    p.add_argument("--lower-bound", type=real(above=0.0, at_most=0.5), default=None, metavar="Q",
                   help="also write lower_bound/: the depth below which the true depth lies with probability "
                        "Q (e.g. 0.1); from --bound if given, else from a calibration (a calibrated checkpoint "
                        "or --calibration)")
    p.add_argument("--bound", default=None, metavar="FILE",
                   help="the learned lower-bound head that --lower-bound uses (`pdcmap train-bound`); "
                        "'default': the shipped model's (pdcmap/models/default.bound.pt, opt-in: see the model "
                        "card); network method only")
    p.add_argument("--range-classifier", default="default", metavar="PT",
                   help="also write beyond_range/: the probability of the beyond-range classifier (`pdcmap "
                        "train-range`; default: the shipped model's) that each pixel's surface lies beyond the "
                        "sensor's range, which the mapping commands' range floor then reads instead of running "
                        "the network again")
    p.add_argument("--no-range-floor", dest="range_floor", action="store_false",
                   help="do not write beyond_range/ (maps with the range floor then run the classifier)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier completion in DIR")
    p.add_argument("--no-copy", action="store_true",
                   help="do not copy the source frames into DIR (it then refers to SEQ by path)")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FOLDER))
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pdcmap.completion.bound import bound_file
    from pdcmap.completion.calibration import check_checkpoint, file_sha256, load_calibration
    from pdcmap.completion.completed_io import complete_sequence
    from pdcmap.completion.pipeline import DEFAULT_CALIBRATION, DEFAULT_MODEL, CompletionPipeline
    from pdcmap.completion.sources import completion_beyond_range, completion_method
    from pdcmap.data.open import open_sequence

    given = None
    if args.calibration is not None:
        if args.uncalibrated:
            raise ConfigError("--calibration and --uncalibrated contradict each other; give one")
        file = DEFAULT_CALIBRATION if args.calibration.strip().lower() == "default" else Path(args.calibration)
        given = load_calibration(file)
    source = completion_method(args.method.strip().lower(), args.checkpoint, calibrated=not args.uncalibrated,
                               calibration=given)
    checkpoint = Path(args.checkpoint) if args.checkpoint else DEFAULT_MODEL
    if given is not None:  # after loading the model, which names a missing checkpoint clearly
        check_checkpoint(given, checkpoint, where=file)
    if args.bound is not None:
        if args.lower_bound is None:
            raise ConfigError("--bound gives the lower bound of --lower-bound Q; give both")
        if not isinstance(source.completer, CompletionPipeline):
            raise ConfigError(f"--bound needs the network method, not {source.method!r}")
        source.completer.attach_bound(args.bound, checkpoint)
    calibration = getattr(source.completer, "calibration", None)
    if args.lower_bound is not None and calibration is None and args.bound is None:
        raise ConfigError("--lower-bound needs a lower-bound head (--bound FILE, `pdcmap train-bound`) or a "
                          "calibration: a calibrated checkpoint or --calibration FILE (`pdcmap calibrate`)"
                          + (", not --uncalibrated" if args.uncalibrated else ""))
    beyond_range = (completion_beyond_range(source.completer, args.range_classifier, args.checkpoint)
                    if args.range_floor else None)
    sequence = open_sequence(args.sequence, kind=args.kind)
    info = {"method": source.method, "checkpoint": source.checkpoint}
    if calibration is not None:
        info["calibration"] = calibration.fingerprint()
    if args.bound is not None:
        info["lower_bound_head"] = file_sha256(bound_file(args.bound))
    summary = complete_sequence(
        sequence, source.completer, args.out, info=info,
        batch_size=args.batch_size, overwrite=args.overwrite, copy_source=not args.no_copy,
        progress=not args.no_progress, lower_bound_q=args.lower_bound, beyond_range=beyond_range,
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
    bound = f" and lower bound at q = {args.lower_bound:g}" if args.lower_bound else ""
    if calibration is not None:
        sigma = f", calibrated sigma{bound}"
    else:
        sigma = f", learned lower bound at q = {args.lower_bound:g}" if args.bound else ""
    if beyond_range is not None:
        sigma += " and the beyond-range probability"
    print(f"completed {summary.n_frames} frames with {source.method}{sigma}{resumed} into {summary.out_dir}"
          f" in {summary.seconds:.1f} s{per_frame}")
    return 0
