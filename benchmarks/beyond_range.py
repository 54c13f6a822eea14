"""How well the beyond-range classifier tells far holes (issue 13's range floor).

For each sequence, every ``len / 24``-th frame, the hole pixels with a true depth: the
share called far (p above each threshold) that truly lie beyond the range (precision),
and the share of those beyond range that are called far (recall). The range is the
sensor's (``meta.yaml``, else ``--range``) for a synthetic sequence, the cut for a real
one seen through ``--range-cut D`` (its raw depth beyond D hidden, scored against that
raw depth), and a real sequence with ``--transplant`` has no pixel beyond range: every
pixel called far there is a false one. Usage::

    python benchmarks/beyond_range.py SEQ... [--json out.json]
    python benchmarks/beyond_range.py ../shared/data/real/rgbd_dataset_freiburg3_teddy --range-cut 2 --range-cut 3 \\
        --transplant

About 1-2 s per frame on two cores (the network at 320 px wide).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.sources import beyond_range_source  # noqa: E402
from pdcmap.completion.train_beyond_range import sensor_range  # noqa: E402
from pdcmap.data.hide import HiddenSequence, HideMode  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.io_utils import atomic_write_text  # noqa: E402

THRESHOLDS = (0.5, 0.9, 0.99)


def score(source, sequence, range_m: float, frames: int = 24) -> dict:
    """Precision and recall of "beyond ``range_m``" at each threshold, on hole pixels."""
    p_all, far_all = [], []
    for i in range(0, len(sequence), max(1, len(sequence) // frames)):
        frame = sequence[i]
        truth = np.asarray(frame.depth_gt, np.float32)
        holes = ~(np.asarray(frame.depth) > 0) & (truth > 0)
        p = source.probability(i, frame)
        p_all.append(p[holes])
        far_all.append(truth[holes] > range_m)
    p, far = np.concatenate(p_all), np.concatenate(far_all)
    row = {"hole_pixels": int(p.size), "beyond_share": float(far.mean()) if p.size else 0.0}
    for t in THRESHOLDS:
        called = p > t
        row[f"p>{t}"] = {"called": int(called.sum()),
                         "precision": float(far[called].mean()) if called.any() else None,
                         "recall": float(called[far].mean()) if far.any() else None}
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequences", nargs="+")
    parser.add_argument("--range", type=float, default=6.0, help="sensor range (m) without a meta.yaml (default 6)")
    parser.add_argument("--range-cut", type=float, action="append", default=[], metavar="D",
                        help="score a real sequence with its depth beyond D m hidden (repeatable)")
    parser.add_argument("--transplant", action="store_true", help="also with transplanted holes (a real sequence)")
    parser.add_argument("--classifier", default="default")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)
    source = beyond_range_source(args.classifier)
    rows = []
    for path in args.sequences:
        seq = open_sequence(path)
        views = []
        if args.range_cut or args.transplant:  # a real sequence: its raw depth is the truth
            views += [(f"range cut {d:g} m", HiddenSequence(seq, HideMode("range", d), 0), d) for d in args.range_cut]
            if args.transplant:
                views.append(("transplanted holes", HiddenSequence(seq, HideMode("transplant"), 0), np.inf))
        else:
            views.append(("own holes", seq, sensor_range(seq, args.range)))
        for name, view, range_m in views:
            row = {"sequence": seq.name, "view": name, "range_m": range_m, **score(source, view, range_m)}
            rows.append(row)
            cells = " | ".join(
                f"{100 * row[f'p>{t}']['precision']:.1f} / {100 * row[f'p>{t}']['recall']:.1f}"
                if row[f"p>{t}"]["precision"] is not None and row[f"p>{t}"]["recall"] is not None
                else f"{row[f'p>{t}']['called']} called" for t in THRESHOLDS)
            print(f"| {seq.name} | {name} | {100 * row['beyond_share']:.1f} % | {cells} |", flush=True)
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
