"""Where the geometry method and the network each win, by the geometry's provenance.

The design study of the ``hybrid`` completion method (model card, "Hybrid completion"):
on each frame, the geometry method (with its per-pixel provenance), the network and the
nearest-valid fill; RMSE on hole pixels per provenance rule, and the hybrid's choice
against the alternatives that were measured. Hole sets: the frames' own holes (range
holes and other holes apart, synthetic frames with ``hole_cause``) and, with ``--hide``,
measured depth hidden (``range:D`` cut, ``transplant``; :mod:`pdcmap.data.hide`).
Usage::

    python benchmarks/hybrid_study.py /work/data/heldout/dev/* --stride 10 \\
        --hide own --hide range:2 --hide range:3 --hide transplant
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.geometric import END_WALL, PROVENANCE_NAMES  # noqa: E402
from pdcmap.completion.hybrid import SOURCE_GEOMETRY, HybridCompletion  # noqa: E402
from pdcmap.completion.methods import load_method  # noqa: E402
from pdcmap.data.frame import HOLE_RANGE  # noqa: E402
from pdcmap.data.hide import HiddenSequence, HideMode  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402


def collect(sequences, hide: str, stride: int, hybrid: HybridCompletion) -> dict[str, dict[str, np.ndarray]]:
    """Per hole pixel: truth, nearest fill, geometry, network, hybrid and provenance."""
    groups: dict[str, dict[str, list]] = {}
    for path in sequences:
        seq = open_sequence(path)
        if hide != "own":
            kind, _, value = hide.partition(":")
            seq = HiddenSequence(seq, HideMode("range", float(value)) if kind == "range" else HideMode(kind))
        for i in range(0, len(seq), stride):
            f = seq[i]
            depth = np.nan_to_num(np.asarray(f.depth, np.float64))
            valid = depth > 0
            if not valid.any():
                continue
            r = hybrid.complete_detailed(f.rgb, f.depth, intrinsics=f.intrinsics, T_WC=f.T_WC)
            _, (rows, cols) = ndimage.distance_transform_edt(~valid, return_indices=True)
            gt = np.nan_to_num(np.asarray(f.depth_gt, np.float64))
            if hide == "own":
                beyond = np.asarray(f.hole_cause) == HOLE_RANGE
                masks = {"range holes": ~valid & (gt > 0) & beyond, "other holes": ~valid & (gt > 0) & ~beyond}
            else:
                masks = {hide: np.asarray(f.extras["hidden"], bool) & (gt > 0)}
            for name, m in masks.items():
                g = groups.setdefault(name, {k: [] for k in ("gt", "nearest", "geometry", "network", "hybrid",
                                                             "provenance", "source")})
                for key, value in (("gt", gt), ("nearest", depth[rows, cols]), ("geometry", r.geometry.depth),
                                   ("network", r.network_depth), ("hybrid", r.depth),
                                   ("provenance", r.geometry.provenance), ("source", r.source)):
                    g[key].append(np.asarray(value)[m])
    return {name: {k: np.concatenate(v) for k, v in g.items()} for name, g in groups.items()}


def rmse(z: np.ndarray, gt: np.ndarray) -> float:
    return float(np.sqrt(np.mean((z - gt) ** 2))) if len(gt) else float("nan")


def report(name: str, g: dict[str, np.ndarray]) -> None:
    gt, prov = g["gt"], g["provenance"]
    ref = rmse(g["nearest"], gt)
    print(f"\n### {name}: {len(gt)} pixels; RMSE (m), ratio to the nearest fill\n")
    print("| rule | share | nearest | geometry | network |")
    print("|---|---|---|---|---|")
    for code, label in PROVENANCE_NAMES.items():
        m = prov == code
        if m.sum():
            print(f"| {label} | {m.mean():.3f} | {rmse(g['nearest'][m], gt[m]):.3f} | "
                  f"{rmse(g['geometry'][m], gt[m]):.3f} | {rmse(g['network'][m], gt[m]):.3f} |")
    supported = np.isin(prov, (1, 2))
    alternatives = {
        "geometry": g["geometry"], "network": g["network"],
        "hybrid (end wall where the network agrees)": g["hybrid"],
        "end wall always geometry": np.where(supported | (prov == END_WALL), g["geometry"], g["network"]),
        "end wall always network": np.where(supported, g["geometry"], g["network"]),
    }
    print("\n| choice | RMSE | ratio |")
    print("|---|---|---|")
    for label, z in alternatives.items():
        print(f"| {label} | {rmse(z, gt):.3f} | {rmse(z, gt) / ref:.2f}x |")
    print(f"\nhybrid took the geometry on {100 * np.mean(g['source'] == SOURCE_GEOMETRY):.1f} % of these pixels")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequences", nargs="+")
    parser.add_argument("--stride", type=int, default=10)
    parser.add_argument("--hide", action="append", default=None,
                        help="'own' (the frames' holes), 'range:D' or 'transplant'; repeatable (default own)")
    args = parser.parse_args(argv)
    hybrid = load_method("hybrid")
    for hide in args.hide or ["own"]:
        for name, g in collect(args.sequences, hide, args.stride, hybrid).items():
            report(name, g)
    return 0


if __name__ == "__main__":
    sys.exit(main())
