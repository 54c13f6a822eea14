"""Can a sequence calibrate the network's sigma on its own depth? (issue 12, calibration)

A calibration fitted on one generator's validation frames carries that split's error law
(model card, "Why it does not transfer"). A sequence being mapped has no ground truth,
but its raw depth is real: hide some of it from the network (pseudo-holes), compare the
completion with the hidden measurement, and the sequence's own error law is known,
without any metres tuned on another scene. This measures whether that law is the law of
the sequence's *real* holes, which is what a self-calibration would be applied to.

Per sequence, on ``--frames`` frames spread over it (the scored frames), the real holes
(synthetic sequences: the sensor's holes, range and other apart, against the ground
truth; real sequences: the pixels ``--range-cut M`` or ``--transplant`` hides, against
the raw depth), and on as many other frames (the calibration frames) three kinds of
pseudo-holes hidden from what the network is given:

- ``cutP``: measured depth beyond the P-th percentile of the sequence's measured depth
  (``--percentiles``; range holes of a shorter range);
- ``transplant``: the holes of another calibration frame laid on this one (other holes).

For each, the normalised errors ``u = log(z / z_true) z / sigma`` (the calibration's,
:func:`pdcmap.completion.calibration.normalised_error`), the sigma factor
:func:`~pdcmap.completion.calibration.sigma_scale` that would put 68 / 95 % of them within
1 / 2 sigma, and, applying each pseudo-hole factor to the real holes, the share of real
hole pixels within 1 / 2 sigma (the issue's target: 60-75 / 88-97 %). A self-calibration
works if the pseudo-hole factor tracks the real-hole factor from sequence to sequence
(the ratio column stays near 1)::

    python benchmarks/self_calibration.py /work/data/heldout/dev/* data/synth/test/* --json out/selfcal.json
    python benchmarks/self_calibration.py ../shared/data/real/rgbd_dataset_freiburg3_teddy --range-cut 2

Measured (session 16, the shipped model; the model card's "Why it does not transfer"): the
ratio of the real holes' factor to the transplanted holes' ranges from 0.3 to 11 over 17
synthetic sequences of both generators, and sigma self-calibrated on pseudo-holes is too
narrow on the real range holes of both held-out-style sequences (the README's "Adapting the
network" saw the same with the adapted model): measured depth hidden on purpose is easier
to complete than where the sensor failed. On teddy the factors agree, because there the
scored holes are hidden measured depth too.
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

from pdcmap.completion.calibration import (GAUSS_1SIGMA, normalised_error, sigma_scale,  # noqa: E402
                                           valid_depth)
from pdcmap.completion.pipeline import CompletionPipeline  # noqa: E402
from pdcmap.data.frame import HOLE_RANGE  # noqa: E402
from pdcmap.data.hide import range_cut_mask, transplant_mask  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.io_utils import atomic_write_text  # noqa: E402

#: Every n-th fit pixel is kept (neighbouring pixels carry nearly the same error).
PIXEL_STRIDE = 3


def scored_frame(frame, range_cut: float | None, donor_depth: np.ndarray | None):
    """``(network input depth, true depth, {region: mask})`` of a scored frame."""
    measured = np.asarray(frame.depth, np.float32)
    if range_cut is not None:
        hidden = range_cut_mask(measured, range_cut)
        return np.where(hidden, 0, measured).astype(np.float32), measured.astype(np.float64), {"range": hidden}
    if donor_depth is not None:
        hidden = transplant_mask(measured, donor_depth)
        return np.where(hidden, 0, measured).astype(np.float32), measured.astype(np.float64), {"other": hidden}
    if frame.depth_gt is None or frame.hole_cause is None:
        raise SystemExit(f"{frame!r} has no ground truth; give --range-cut M or --transplant for a real sequence")
    true = np.asarray(frame.depth_gt, np.float64)
    holes = ~valid_depth(measured) & valid_depth(true)
    beyond = np.asarray(frame.hole_cause) == HOLE_RANGE
    return measured, true, {"range": holes & beyond, "other": holes & ~beyond}


def errors(depth: np.ndarray, sigma: np.ndarray, true: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(2, N)``: the normalised errors ``u`` (log) and ``(z - z_true) / sigma`` of the
    pixels of ``mask`` where all three are valid."""
    ok = mask & valid_depth(depth) & valid_depth(sigma) & (true > 0)
    u = normalised_error(depth[ok], sigma[ok], true[ok])
    e = (depth[ok] - true[ok]) / sigma[ok]
    keep = np.isfinite(u) & np.isfinite(e)
    return np.stack([u[keep], e[keep]])[:, ::PIXEL_STRIDE]


def within(e: np.ndarray, factor: float) -> tuple[float, float]:
    """Shares (%) of ``|z - z_true| <= k * factor * sigma`` for k = 1, 2 (as
    ``calibration_coverage.py`` counts them)."""
    a = np.abs(e)
    return float(100 * np.mean(a <= factor)), float(100 * np.mean(a <= 2 * factor))


def study(path: str, pipe: CompletionPipeline, n_frames: int, percentiles: list[float],
          range_cut: float | None, transplant: bool) -> dict:
    """The errors of one sequence's real holes and pseudo-holes, and what a self-calibration gives."""
    seq = open_sequence(path)
    n = len(seq)
    scored = np.unique(np.linspace(0, n - 1, n_frames).round().astype(int))
    calib = np.unique(np.clip(scored + max(1, n // (2 * n_frames)), 0, n - 1))
    u: dict[str, list[np.ndarray]] = {}  # (2, N) per frame: log-normalised and linear-normalised errors
    for k, i in enumerate(tqdm(scored, desc=f"{Path(path).name} scored", unit="frame", leave=False)):
        frame = seq[i]
        donor = seq[scored[(k + len(scored) // 2) % len(scored)]].depth if transplant else None
        raw, true, regions = scored_frame(frame, range_cut, donor)
        depth, sigma = pipe.complete(frame.rgb, raw)
        for region, mask in regions.items():
            u.setdefault(f"real_{region}", []).append(errors(depth, sigma, true, mask))
    # pseudo-holes: hidden from what the network is given (a real sequence's input is its cut depth)
    inputs = [(seq[i].rgb, scored_frame(seq[i], range_cut, None)[0] if range_cut is not None
               else np.asarray(seq[i].depth, np.float32)) for i in calib]
    measured = np.concatenate([d[valid_depth(d)][::17] for _, d in inputs])
    hides = {f"cut{p:g}": [range_cut_mask(d, float(np.percentile(measured, p))) for _, d in inputs]
             for p in percentiles}
    hides["transplant"] = [transplant_mask(d, inputs[(k + len(inputs) // 2) % len(inputs)][1])
                           for k, (_, d) in enumerate(inputs)]
    for kind, masks in hides.items():
        for (rgb, d), hidden in zip(inputs, masks):
            depth, sigma = pipe.complete(rgb, np.where(hidden, 0, d).astype(np.float32))
            u.setdefault(kind, []).append(errors(depth, sigma, d.astype(np.float64), hidden))
    u_all = {k: np.concatenate(v, axis=1) for k, v in u.items()}
    out = {"sequence": path, "n_pixels": {k: int(v.shape[1]) for k, v in u_all.items()},
           "factor": {k: sigma_scale(np.abs(v[0])) for k, v in u_all.items() if v.size},
           "self_calibrated_within_1_2_sigma": {}}
    for real in (k for k in u_all if k.startswith("real_") and u_all[k].size):
        out["self_calibrated_within_1_2_sigma"][real] = {
            "network": within(u_all[real][1], 1.0),
            **{kind: within(u_all[real][1], out["factor"][kind]) for kind in hides if kind in out["factor"]}}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sequences", nargs="+")
    p.add_argument("--checkpoint", default=None, help="network (default: the shipped model)")
    p.add_argument("--frames", type=int, default=24, help="scored frames per sequence (as many calibration frames)")
    p.add_argument("--percentiles", default="50,70,85", help="range cuts of the pseudo-holes")
    p.add_argument("--range-cut", type=float, default=None, metavar="M",
                   help="real frames: the real holes are the raw depth beyond M metres")
    p.add_argument("--transplant", action="store_true", help="real frames: the real holes are transplanted ones")
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args(argv)
    if args.frames < 2:
        raise SystemExit("--frames must be at least 2")
    percentiles = [float(v) for v in args.percentiles.split(",") if v.strip()]
    pipe = CompletionPipeline.from_checkpoint(args.checkpoint, calibrated=False)
    results = [study(s, pipe, args.frames, percentiles, args.range_cut, args.transplant) for s in args.sequences]
    kinds = [f"cut{p:g}" for p in percentiles] + ["transplant"]
    print(f"sigma factor that puts {100 * GAUSS_1SIGMA:.0f} / 95 % of the errors within 1 / 2 sigma; real holes "
          "within 1 / 2 sigma with the network's sigma and self-calibrated by each pseudo-hole kind")
    print("| sequence | holes | real factor | " + " | ".join(f"{k} factor" for k in kinds)
          + " | real / transplant | within 1 / 2 sigma: network | " + " | ".join(kinds) + " |")
    for r in results:
        for real, cov in r["self_calibrated_within_1_2_sigma"].items():
            f = r["factor"]
            ratio = f[real] / f["transplant"] if f.get("transplant") else float("nan")
            print(f"| {Path(r['sequence']).name} | {real[5:]} | {f[real]:.2f} | "
                  + " | ".join(f"{f.get(k, float('nan')):.2f}" for k in kinds) + f" | {ratio:.2f} | "
                  + " | ".join(f"{a:.0f} / {b:.0f}" for a, b in (cov[k] for k in ["network", *kinds] if k in cov))
                  + " |")
    if args.json:
        atomic_write_text(args.json, json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
