"""How far the 1 sigma free-space-only carve reaches, completion by completion (issue 12/13).

For a sequence with ground truth and one or more ``pdcmap complete`` folders of it, the
hole pixels apart by cause (range holes: true depth beyond the sensor's range; other
holes), as ratios to the true depth t: the completed depth d (10 / 50 / 90 % quantiles),
sigma (median), and where a free-space-only pixel's carve ends under the default 1 sigma
margin, d - sigma (quantiles), with the share of pixels whose carve passes the true
surface. Maps of two completions can differ through either their depth or their sigma
scale; this tells which. Usage::

    python benchmarks/carve_reach.py SEQ --completion NAME=COMP [--completion NAME=COMP ...] \\
        [--stride 10] [--margin 1]

Prints one markdown table row per completion.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.cli._common_args import named_path  # noqa: E402
from pdcmap.completion.completed_io import read_completion  # noqa: E402
from pdcmap.completion.train_beyond_range import sensor_range  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402


def reach_ratios(seq, comp, range_m: float, stride: int, margin: float) -> dict[str, np.ndarray]:
    """Per region (``range``, ``other``), an array (3, N): d / t, sigma / t, (d - k sigma) / t."""
    out: dict[str, list[np.ndarray]] = {"range": [], "other": []}
    for i in range(0, len(seq), stride):
        frame = seq[i]
        if frame.depth_gt is None:
            raise SystemExit(f"{seq.name}: frame {i} has no ground-truth depth")
        raw = np.nan_to_num(frame.depth)
        truth = frame.depth_gt
        depth, sigma = comp.load_completion(i)
        hole = (raw <= 0) & (truth > 0) & (depth > 0)
        for region, mask in (("range", hole & (truth > range_m)), ("other", hole & (truth <= range_m))):
            t = truth[mask]
            out[region].append(np.stack([depth[mask] / t, sigma[mask] / t, (depth[mask] - margin * sigma[mask]) / t]))
    return {k: np.concatenate(v, axis=1) if v else np.zeros((3, 0)) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequence", help="a sequence with ground-truth depth")
    ap.add_argument("--completion", action="append", type=named_path, required=True, metavar="NAME=COMP",
                    help="a `pdcmap complete` folder of the sequence (repeat)")
    ap.add_argument("--stride", type=int, default=10, help="every N-th frame")
    ap.add_argument("--margin", type=float, default=1.0, help="the free-only margin, in sigmas")
    args = ap.parse_args()
    seq = open_sequence(args.sequence)
    range_m = sensor_range(seq, 6.0)
    print(f"{seq.name}: every {args.stride}th frame, range holes beyond {range_m:g} m, margin {args.margin:g} sigma")
    print("| completion | range holes: d / t (10 / 50 / 90 %) | sigma / t (median) | carve end / t (10 / 50 / 90 %) "
          "| carve past the surface | other holes: carve end / t (50 / 90 %) | carve past the surface |")
    print("|---|---|---|---|---|---|---|")

    def q(x: np.ndarray, ps: list[int]) -> str:
        return " / ".join(f"{v:.2f}" for v in np.percentile(x, ps)) if x.size else "-"

    for name, path in args.completion:
        r = reach_ratios(seq, read_completion(path, seq), range_m, args.stride, args.margin)
        rng, oth = r["range"], r["other"]
        past_r = f"{100 * (rng[2] > 1).mean():.1f} %" if rng.size else "-"
        past_o = f"{100 * (oth[2] > 1).mean():.1f} %" if oth.size else "-"
        med = f"{np.median(rng[1]):.2f}" if rng.size else "-"
        print(f"| {name} | {q(rng[0], [10, 50, 90])} | {med} | {q(rng[2], [10, 50, 90])} | {past_r} "
              f"| {q(oth[2], [50, 90])} | {past_o} |", flush=True)


if __name__ == "__main__":
    main()
