"""Coverage of the completion network's sigma and lower bounds, before and after a calibration.

For hole pixels (no raw depth, ground truth known), range holes and other holes apart:
the share of true depths within 1 / 2 sigma of the completed depth with the network's
own sigma ("before") and with the calibrated sigma ("after"), and the share of true
depths at or above the calibrated lower bound at q = 0.05 / 0.1 / 0.2 (nominal 95 / 90 /
80 %), with the median of lower bound / completed depth (how far below the completion
the bound lies: 1 would be the completion itself, near 0 a bound that says nothing).

Synthetic sequences (with ``depth_gt`` and ``hole_cause``) are scored on their holes.
Real sequences take ``--range-cut M``: raw depth beyond M metres is hidden from the
network and is the truth of those pixels, which are the range holes (the sequence's own
holes have no truth and are not scored). Usage::

    python benchmarks/calibration_coverage.py /work/data/heldout/dev/* --json out/cov_dev.json
    python benchmarks/calibration_coverage.py ../shared/data/real/rgbd_dataset_freiburg3_teddy \\
        --range-cut 2 --stride 25 --json out/cov_teddy_2m.json

``--hide MODE`` (``range:M``, ``transplant``, any :mod:`pdcmap.data.hide` mode) scores a
real sequence on the pixels that mode hides instead (transplanted holes are "other holes").

The calibration is the shipped one (``pdcmap/models/default.calibration.json``) unless
``--calibration FILE`` is given; the network is the checkpoint's, run uncalibrated. With
``--bound FILE`` (a ``pdcmap train-bound`` head; ``default``: the shipped model's) the
lower bounds are the head's instead of the calibration's (sigma columns unchanged)::

    python benchmarks/calibration_coverage.py SEQ... --bound default --stride 10
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.calibration import (check_checkpoint, hole_features, load_calibration,  # noqa: E402
                                           valid_depth)
from pdcmap.completion.pipeline import DEFAULT_CALIBRATION, DEFAULT_MODEL, CompletionPipeline  # noqa: E402
from pdcmap.data.frame import HOLE_RANGE  # noqa: E402
from pdcmap.data.hide import HiddenSequence, parse_hide_mode  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.io_utils import atomic_write_text  # noqa: E402

QS = (0.05, 0.1, 0.2)
REGIONS = ("holes", "range_holes", "other_holes")


class Tally:
    """Counts of one region over frames (plus a subsample of lower bound / depth)."""

    def __init__(self) -> None:
        self.n = 0
        self.counts: dict[str, int] = {}
        self.lb_ratio: dict[float, list[np.ndarray]] = {q: [] for q in QS}

    def add(self, depth, sigma, sigma_cal, true, lower) -> None:
        err = np.abs(depth.astype(np.float64) - true)
        self.n += int(err.size)
        for k in (1, 2):
            self._count(f"before_{k}sigma", err <= k * sigma)
            self._count(f"after_{k}sigma", err <= k * sigma_cal)
        for q, lb in lower.items():
            self._count(f"above_lb_q{q:g}", true >= lb)
            self.lb_ratio[q].append((lb / depth)[::7].astype(np.float32))

    def _count(self, key: str, hits: np.ndarray) -> None:
        self.counts[key] = self.counts.get(key, 0) + int(np.count_nonzero(hits))

    def result(self) -> dict:
        out = {"n_pixels": self.n}
        for key, v in self.counts.items():
            out[key] = v / self.n if self.n else float("nan")
        for q, parts in self.lb_ratio.items():
            if parts:
                out[f"median_lb_over_depth_q{q:g}"] = float(np.median(np.concatenate(parts)))
        return out


def frame_truth(frame, range_cut: float | None, hidden_kind: str | None = None):
    """``(network input depth, true depth, {region: mask})`` of one frame (``hidden_kind``:
    the hide mode's kind when the frame comes from a ``HiddenSequence``)."""
    if hidden_kind is not None:
        hidden = np.asarray(frame.extras["hidden"], bool)
        region = "range_holes" if hidden_kind == "range" else "other_holes"
        return np.asarray(frame.depth, np.float32), np.asarray(frame.depth_gt, np.float64), \
            {"holes": hidden, region: hidden}
    if range_cut is None:
        if frame.depth_gt is None:
            raise SystemExit(f"{frame!r} has no ground-truth depth; give --range-cut for a real sequence")
        raw, true = np.asarray(frame.depth, np.float32), np.asarray(frame.depth_gt, np.float64)
        holes = ~valid_depth(raw) & valid_depth(true)
        beyond = (np.asarray(frame.hole_cause) == HOLE_RANGE) if frame.hole_cause is not None else None
        regions = {"holes": holes}
        if beyond is not None:
            regions.update(range_holes=holes & beyond, other_holes=holes & ~beyond)
        return raw, true, regions
    measured = np.asarray(frame.depth, np.float32)
    hidden = valid_depth(measured) & (measured > range_cut)
    raw = np.where(hidden, 0.0, measured).astype(np.float32)
    return raw, measured.astype(np.float64), {"holes": hidden, "range_holes": hidden}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sequences", nargs="+")
    p.add_argument("--checkpoint", default=None, help="network (default: the shipped model)")
    p.add_argument("--calibration", default=None, help="calibration file (default: the shipped one)")
    p.add_argument("--range-cut", type=float, default=None, metavar="M",
                   help="real frames: hide raw depth beyond M metres, score those pixels")
    p.add_argument("--hide", default=None, metavar="MODE",
                   help="real frames: hide the measured depth this mode hides (range:M, transplant, ...), "
                        "score those pixels")
    p.add_argument("--bound", default=None, metavar="FILE",
                   help="lower bounds from this lower-bound head ('default': the shipped one)")
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--max-frames", type=int, default=None, help="per sequence")
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args(argv)

    checkpoint = Path(args.checkpoint) if args.checkpoint else DEFAULT_MODEL
    cal_path = Path(args.calibration) if args.calibration else DEFAULT_CALIBRATION
    cal = load_calibration(cal_path)
    check_checkpoint(cal, checkpoint, where=cal_path)
    pipe = CompletionPipeline.from_checkpoint(checkpoint, calibrated=False, lower_bound=args.bound)
    mode = parse_hide_mode(args.hide) if args.hide else None
    tallies = {r: Tally() for r in REGIONS}
    n_frames = 0
    for path in args.sequences:
        seq = open_sequence(path)
        if mode is not None:
            seq = HiddenSequence(seq, mode, seed=0)
        idx = list(range(0, len(seq), args.stride))[:args.max_frames]
        for i in tqdm(idx, desc=Path(path).name, unit="frame"):
            frame = seq[i]
            raw, true, regions = frame_truth(frame, args.range_cut, None if mode is None else mode.kind)
            if args.bound:
                depth, sigma, lower = pipe.complete_with_bounds(frame.rgb, raw, QS)
            else:
                depth, sigma = pipe.complete(frame.rgb, raw)
            features = hole_features(raw, depth, sigma)
            sigma_cal = cal.calibrated_sigma(raw, depth, sigma, features)
            if not args.bound:
                lower = {q: cal.lower_bound(raw, depth, sigma, q, features) for q in QS}
            ok = valid_depth(depth) & valid_depth(sigma)
            for region, mask in regions.items():
                m = mask & ok
                tallies[region].add(depth[m], sigma[m], sigma_cal[m], true[m], {q: lb[m] for q, lb in lower.items()})
            n_frames += 1
    results = {"sequences": [str(s) for s in args.sequences], "n_frames": n_frames, "stride": args.stride,
               "range_cut_m": args.range_cut, "hide": args.hide, "bound": args.bound,
               "checkpoint": str(checkpoint), "calibration": str(cal_path),
               "calibration_fingerprint": cal.fingerprint(),
               "regions": {r: t.result() for r, t in tallies.items() if t.n}}
    print(f"{n_frames} frames; calibration {cal_path} ({cal.fingerprint()})"
          + (f"; lower bounds from the head {args.bound}" if args.bound else ""))
    print("| region | pixels | within 1 / 2 sigma before | after | true depth above lower bound q = 0.05 / 0.1 / 0.2 "
          "| median lower bound / depth at q = 0.1 |")
    for region, r in results["regions"].items():
        print(f"| {region} | {r['n_pixels']} | {100 * r['before_1sigma']:.1f} / {100 * r['before_2sigma']:.1f} | "
              f"{100 * r['after_1sigma']:.1f} / {100 * r['after_2sigma']:.1f} | "
              f"{100 * r['above_lb_q0.05']:.1f} / {100 * r['above_lb_q0.1']:.1f} / {100 * r['above_lb_q0.2']:.1f} | "
              f"{r['median_lb_over_depth_q0.1']:.2f} |")
    if args.json:
        atomic_write_text(args.json, json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
