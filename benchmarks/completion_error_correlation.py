"""How correlated are completion errors from view to view, compared with sensor noise?

The map sums log-odds as if every observation were independent. This measures whether
the completion's are (issue 13, DESIGN §3.6 "correlated completion evidence"). For each
pair of frames (i, j) of a synthetic sequence at most ``--max-lag`` frames apart, hole
pixels of frame i are back-projected with their *true* depth, projected into frame j and
kept where frame j sees the same surface point (its true depth agrees within 2 %) and is
a hole there too; the pair of normalised errors ``e = (z_completed - z_true) / sigma``
(network sigma) is collected. The same is done for raw depth on measured pixels with the
sensor model's sigma. The correlation rho of the pairs gives the effective number of
independent views of a point seen n times, ``n_eff = n / (1 + (n - 1) rho)``, which tends
to ``1 / rho``.

Measured on the training generator's validation scenes (``make-dataset`` val split, 6 x
50 frames, every 2nd frame, shipped model): completion rho 0.54-0.91 (mean 0.80, Spearman
0.38-0.87), sensor noise rho 0.00-0.08. Usage::

    python benchmarks/completion_error_correlation.py SEQ [SEQ ...] --stride 2 --max-lag 60
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.geometry import back_project  # noqa: E402
from pdcmap.completion.sources import completion_source  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.evaluation.fusion import model_sigma, valid_depth_mask  # noqa: E402
from pdcmap.mapping.config import sensor_preset  # noqa: E402

#: Pixels drawn per frame pair and source, to bound the work.
MAX_PIXELS_PER_PAIR = 4000


def frame_errors(frame, depth_c, sigma_c, sensor):
    """Masks and normalised errors of one frame: completion on holes, raw on measured pixels."""
    raw = np.where(valid_depth_mask(frame.depth), frame.depth, 0).astype(np.float32)
    gt = np.asarray(frame.depth_gt, np.float32)
    hole = (raw <= 0) & (depth_c > 0) & (sigma_c > 0) & (gt > 0)
    measured = (raw > 0) & (gt > 0)
    e_c = np.where(hole, (depth_c - gt) / np.maximum(sigma_c, 1e-6), np.nan)
    e_r = np.where(measured, (raw - gt) / np.maximum(model_sigma(raw, sensor), 1e-6), np.nan)
    return gt, {"completion": (hole, e_c), "sensor": (measured, e_r)}


def error_pairs(a, b, rng) -> dict[str, np.ndarray]:
    """(n, 2) error pairs of the same surface points seen by frames ``a`` and ``b``."""
    (fa, gta, srca), (fb, gtb, srcb) = a, b
    points = back_project(gta, fa.intrinsics)
    T_ba = np.linalg.inv(fb.T_WC) @ fa.T_WC
    h, w = gtb.shape
    out = {}
    for name, (mask_a, err_a) in srca.items():
        mask_b, err_b = srcb[name]
        ys, xs = np.nonzero(mask_a)
        if len(ys) > MAX_PIXELS_PER_PAIR:
            pick = rng.choice(len(ys), MAX_PIXELS_PER_PAIR, replace=False)
            ys, xs = ys[pick], xs[pick]
        p = points[ys, xs] @ T_ba[:3, :3].T + T_ba[:3, 3]
        z = p[:, 2]
        ok = z > 0.1
        zs = np.where(ok, z, 1.0)
        u = np.round(p[:, 0] / zs * fb.intrinsics.fx + fb.intrinsics.cx).astype(np.int64)
        v = np.round(p[:, 1] / zs * fb.intrinsics.fy + fb.intrinsics.cy).astype(np.int64)
        ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
        u, v, z, ys, xs = u[ok], v[ok], z[ok], ys[ok], xs[ok]
        same = (np.abs(gtb[v, u] - z) < 0.02 * z) & mask_b[v, u]  # the same point, visible, same source
        out[name] = np.stack([err_a[ys[same], xs[same]], err_b[v[same], u[same]]], 1)
    return out


def correlation(pairs: np.ndarray) -> dict[str, float]:
    """Pearson (errors clipped to +-5 sigma) and Spearman correlation of error pairs."""
    pairs = pairs[np.isfinite(pairs).all(1)]
    if len(pairs) < 3:
        return {"pairs": int(len(pairs)), "rho": float("nan"), "rho_spearman": float("nan")}
    clipped = np.clip(pairs, -5, 5)
    ranks = np.argsort(np.argsort(pairs, axis=0), axis=0)
    return {"pairs": int(len(pairs)), "rho": float(np.corrcoef(clipped.T)[0, 1]),
            "rho_spearman": float(np.corrcoef(ranks.T)[0, 1])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequences", nargs="+", help="synthetic sequences (with depth_gt)")
    parser.add_argument("--completion", help="a `pdcmap complete` folder (one sequence only); default the network")
    parser.add_argument("--checkpoint", help="network checkpoint (default: the shipped model)")
    parser.add_argument("--preset", default="interiornet")
    parser.add_argument("--stride", type=int, default=2)
    parser.add_argument("--max-lag", type=int, default=60, help="frames apart at most")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    if args.completion and len(args.sequences) > 1:
        parser.error("--completion goes with one sequence")
    sensor = sensor_preset(args.preset)
    source = completion_source(args.completion, checkpoint=args.checkpoint)
    results = {}
    for path in args.sequences:
        seq = open_sequence(path)
        source.check(seq)
        indices = list(range(0, len(seq), args.stride))
        frames = []
        for i in indices:
            f = seq[i]
            if f.depth_gt is None or f.T_WC is None:
                raise SystemExit(f"{path}: frame {i} has no ground-truth depth or pose")
            depth_c, sigma_c = source.complete(i, f)
            gt, sources = frame_errors(f, depth_c, sigma_c, sensor)
            frames.append((f, gt, sources))
        pairs: dict[str, list[np.ndarray]] = {"completion": [], "sensor": []}
        rng = np.random.default_rng(0)
        for a in range(len(frames)):
            for b in range(len(frames)):
                if a != b and abs(indices[a] - indices[b]) <= args.max_lag:
                    for name, p in error_pairs(frames[a], frames[b], rng).items():
                        pairs[name].append(p)
        results[str(path)] = {name: correlation(np.concatenate(p) if p else np.zeros((0, 2)))
                              for name, p in pairs.items()}
        print(path, json.dumps(results[str(path)]), flush=True)
    rho = np.nanmean([r["completion"]["rho"] for r in results.values()])
    print(f"mean completion rho {rho:.3f}: n views count as at most {1 / rho:.2f} independent ones")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
