"""``pdcmap calibrate --checkpoint PT --data SEQ... --out PT2``: fit the sigma calibration."""

from __future__ import annotations

import argparse

from pdcmap.cli._common_args import FILE, add_progress_option, declare_outputs, positive_int, real
from pdcmap.errors import ConfigError


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calibrate",
        help="fit the network's sigma calibration and lower bounds on validation frames",
        description="Run the network of --checkpoint (its own, uncalibrated sigma) on validation sequences "
                    "with ground-truth depth (e.g. the val scenes of `pdcmap make-dataset`; never the "
                    "frames you will score it on), fit per-regime sigma scales and quantiles of the signed "
                    "normalised error (pdcmap.completion.calibration), and write a copy of the checkpoint "
                    "carrying the calibration in its metadata. Models loaded from it return the calibrated "
                    "sigma, and give lower bounds (`pdcmap complete --lower-bound Q`).",
    )
    p.add_argument("--checkpoint", default=None, metavar="PT",
                   help="model checkpoint to calibrate (default: the shipped model)")
    p.add_argument("--data", nargs="+", required=True, metavar="SEQ", help="validation sequences with ground truth")
    p.add_argument("--out", required=True, metavar="PT2",
                   help="calibrated checkpoint to write, or, ending in .json, a calibration file alone "
                        "(`pdcmap complete --calibration FILE`)")
    p.add_argument("--space", choices=("log", "linear"), default="log",
                   help="normalise the error of log depth by the relative sigma (default) or depth by sigma")
    p.add_argument("--dist-bins", default=None, metavar="LIST",
                   help="hole regimes by distance to the nearest measurement, in image widths, e.g. "
                        "0.01,0.03,0.08 (default: none, one regime for all holes)")
    p.add_argument("--depth-bins", default=None, metavar="LIST",
                   help="hole regimes also by completed depth in metres, e.g. 3,6 (default: none)")
    p.add_argument("--balance", action="store_true",
                   help="weigh every sequence the same in each regime (default: every pixel)")
    p.add_argument("--min-count", type=positive_int, default=2000, metavar="N",
                   help="regimes with fewer fit pixels take the values of all holes (default 2000)")
    p.add_argument("--stride", type=positive_int, default=1, metavar="N", help="every N-th frame (default 1)")
    p.add_argument("--max-frames", type=positive_int, default=None, metavar="N", help="at most N frames per sequence")
    p.add_argument("--batch-size", type=positive_int, default=4, metavar="N", help="frames per network call")
    p.add_argument("--keep-measured", type=real(above=0.0, at_most=1.0), default=0.05, metavar="F",
                   help="share of measured pixels kept for the fit (default 0.05)")
    add_progress_option(p)
    declare_outputs(p, out=("--out", FILE))
    p.set_defaults(func=run)
    return p


def _edges(text: str | None, option: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    if text.strip().lower() in ("", "none"):
        return ()
    try:
        edges = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"{option}: expected comma-separated numbers, got {text!r}") from None
    if list(edges) != sorted(set(edges)) or not all(0 < v < float("inf") for v in edges):
        raise ConfigError(f"{option}: bin edges must be positive, finite and increasing, got {text!r}")
    return edges


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pdcmap.completion.calibration import DEFAULT_BINS, calibrate_method, file_sha256, save_calibration
    from pdcmap.completion.checkpoint import save_with_metadata
    from pdcmap.completion.pipeline import DEFAULT_MODEL, CompletionPipeline
    from pdcmap.data.open import open_sequence

    bins = dict(DEFAULT_BINS)
    for name, text, option in (("dist", args.dist_bins, "--dist-bins"), ("depth", args.depth_bins, "--depth-bins")):
        edges = _edges(text, option)
        if edges is not None:
            bins[name] = edges
    bins = {k: v for k, v in bins.items() if v}  # none at all: one regime for every hole
    checkpoint = Path(args.checkpoint) if args.checkpoint else DEFAULT_MODEL
    pipe = CompletionPipeline.from_checkpoint(checkpoint, calibrated=False)
    sequences = [open_sequence(s) for s in args.data]
    info = {"fitted_on": [str(s.location) for s in sequences], "stride": args.stride, "max_frames": args.max_frames,
            "checkpoint": str(checkpoint), "checkpoint_sha256": file_sha256(checkpoint), "min_count": args.min_count,
            "balance": args.balance}
    calibration = calibrate_method(pipe, sequences, bins=bins, space=args.space, min_count=args.min_count,
                                   balance=args.balance, stride=args.stride, max_frames=args.max_frames,
                                   batch_size=args.batch_size, keep_measured=args.keep_measured, info=info,
                                   progress=not args.no_progress)
    before, after = calibration.info["hole_coverage_before"], calibration.info["hole_coverage_after"]
    if Path(args.out).suffix.lower() == ".json":
        save_calibration(calibration, args.out)
    else:
        save_with_metadata(checkpoint, args.out, {"calibration": calibration.to_dict()})
    print(calibration.summary())
    print(f"hole pixels of the fit frames: within 1 / 2 sigma {100 * before['within_1sigma']:.1f} / "
          f"{100 * before['within_2sigma']:.1f} % before, {100 * after['within_1sigma']:.1f} / "
          f"{100 * after['within_2sigma']:.1f} % after; true depth above the lower bound at q = 0.05 / 0.1 / 0.2: "
          f"{100 * after['above_lb_q0.05']:.1f} / {100 * after['above_lb_q0.1']:.1f} / "
          f"{100 * after['above_lb_q0.2']:.1f} %")
    print(f"wrote {args.out} ({calibration.info['n_frames']} frames, {calibration.info['n_pixels']} pixels)")
    return 0
