"""How good are the normals the completion network is fed? (issue 12)

For synthetic sequences with ground-truth normals (``pdcmap synth``, either style),
pooled over the frames: the angular error of

- ``network``: the shipped (or ``--checkpoint``) normal network, from RGB + raw depth;
- ``raw depth``: plane fits to the raw depth (:func:`pdcmap.completion.geometry.depth_normals`),
  defined only on measured pixels whose neighbourhood is one flat surface;
- ``raw depth, nearest fill``: the same, each pixel without a plane fit (holes included)
  taking the normal of the nearest pixel with one (a baseline for hole normals);
- ``geometry``: the normals the ``geometry`` completion method solves with
  (:func:`pdcmap.completion.geometric.hole_normals`: room planes grown into the holes by
  colour, an inferred end wall, facing walls in far holes, else the nearest fit);

on measured pixels and on hole pixels (raw depth missing, ground truth present): mean and
median error and the share within 11.25 / 22.5 / 30 degrees, with the share of pixels each
method covers. The shipped normal network is nearly constant (model card, "The normal
network"). Usage::

    python benchmarks/normals_eval.py SEQ [SEQ ...] --stride 5 [--checkpoint PT] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.geometric import GeometryCompletion  # noqa: E402
from pdcmap.completion.geometry import depth_normals  # noqa: E402
from pdcmap.completion.metrics import normal_metrics  # noqa: E402
from pdcmap.completion.pipeline import CompletionPipeline  # noqa: E402
from pdcmap.data.frame import HOLE_RANGE  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.evaluation.fusion import valid_depth_mask  # noqa: E402


def nearest_fill(normals: np.ndarray, defined: np.ndarray) -> np.ndarray:
    """Every pixel takes the normal of the nearest ``defined`` pixel (zeros if none)."""
    if not defined.any():
        return np.zeros_like(normals)
    _, (rows, cols) = ndimage.distance_transform_edt(~defined, return_indices=True)
    return normals[rows, cols]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequences", nargs="+")
    parser.add_argument("--checkpoint", help="default: the shipped model")
    parser.add_argument("--stride", type=int, default=5)
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    pipeline = CompletionPipeline.from_checkpoint(args.checkpoint)
    geometry = GeometryCompletion()
    pooled: dict[tuple[str, str], list[np.ndarray]] = {}
    for path in args.sequences:
        seq = open_sequence(path)
        for i in range(0, len(seq), args.stride):
            f = seq[i]
            if f.normals_gt is None:
                raise SystemExit(f"{path}: frame {i} has no ground-truth normals (a synthetic sequence is needed)")
            measured = valid_depth_mask(f.depth)
            regions = {"measured": measured, "holes": ~measured}
            if f.hole_cause is not None:
                regions["range holes"] = ~measured & (f.hole_cause == HOLE_RANGE)
                regions["other holes"] = ~measured & (f.hole_cause != HOLE_RANGE)
            fitted, defined = depth_normals(np.where(measured, f.depth, 0), f.intrinsics)
            geo = geometry.hole_normals(f.rgb, f.depth, f.intrinsics, f.T_WC)
            predictions = {"network": pipeline.auxiliary_outputs(f.rgb, f.depth)[0], "raw depth": fitted,
                           "raw depth, nearest fill": nearest_fill(fitted, defined), "geometry": geo.normals}
            for method, normals in predictions.items():
                for region, mask in regions.items():
                    # keep the pixels, pool them (every pixel of every frame weighs the same)
                    pooled.setdefault((method, region), []).append(
                        np.concatenate([normals[mask], f.normals_gt[mask]], axis=1))
    results = {}
    print("| method | region | mean (deg) | median (deg) | within 11.25 / 22.5 / 30 deg | coverage |")
    print("|---|---|---|---|---|---|")
    for (method, region), parts in pooled.items():
        both = np.concatenate(parts)
        m = normal_metrics(both[:, :3], both[:, 3:])
        results[f"{method}, {region}"] = m
        print(f"| {method} | {region} | {m['mean_deg']:.1f} | {m['median_deg']:.1f} | "
              f"{100 * m['within_11.25']:.1f} / {100 * m['within_22.5']:.1f} / {100 * m['within_30']:.1f} % | "
              f"{100 * m['coverage']:.1f} % |")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
