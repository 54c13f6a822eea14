"""Which rule of the ``geometry`` completion method puts depth beyond the true surface?

For mapping, an overshoot (completed depth beyond the truth) is what creates false free
space, so RMSE is not the measure: per provenance rule of
:meth:`pdcmap.completion.geometric.GeometryCompletion.complete_detailed` (thin hole, room
plane, end wall, facing wall, free continuation), on the hole pixels of frames with
ground truth, this prints the share completed more than ``--tolerance`` beyond the true
depth and the volume between the true and the completed surface over those pixels (the
free space one view would carve wrongly, before any margin: the frustum volume
``(z^3 - z_true^3) / (3 fx fy)`` per pixel, m³ per frame). Usage::

    python benchmarks/geometry_overshoot.py data/office_3000008 --stride 10
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.geometric import PROVENANCE_NAMES, GeometryCompletion  # noqa: E402
from pdcmap.completion.metrics import overshoot_volume  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402


def overshoot_by_rule(sequence, stride: int, tolerance: float) -> tuple[int, dict[str, tuple[int, int, float]]]:
    """Frames used and, per rule name, (hole pixels, overshooting pixels, overshoot volume m³)."""
    method = GeometryCompletion()
    totals: dict[str, list] = {}
    frames = range(0, len(sequence), stride)
    for i in frames:
        frame = sequence[i]
        if frame.depth_gt is None:
            raise SystemExit(f"{sequence.name}: frame {i} has no ground-truth depth")
        result = method.complete_detailed(frame.rgb, frame.depth, frame.intrinsics, frame.T_WC)
        hole = ~(frame.depth > 0) & (frame.depth_gt > 0)
        for code, name in PROVENANCE_NAMES.items():
            mask = hole & (result.provenance == code)
            if not mask.any():
                continue
            z, true = result.depth[mask].astype(np.float64), frame.depth_gt[mask].astype(np.float64)
            over = z > (1.0 + tolerance) * true
            volume = overshoot_volume(z, true, frame.intrinsics.fx, frame.intrinsics.fy, tolerance)
            row = totals.setdefault(name, [0, 0, 0.0])
            row[0] += int(mask.sum())
            row[1] += int(over.sum())
            row[2] += volume
    return len(frames), {name: tuple(row) for name, row in totals.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequences", nargs="+", help="sequences with ground-truth depth")
    parser.add_argument("--stride", type=int, default=10, help="every N-th frame (default 10)")
    parser.add_argument("--tolerance", type=float, default=0.1,
                        help="relative overshoot that counts (default 0.1: 10 %% beyond the truth)")
    args = parser.parse_args(argv)
    for path in args.sequences:
        n, rows = overshoot_by_rule(open_sequence(path), max(1, args.stride), args.tolerance)
        print(f"\n{path}: {n} frames")
        print(f"| rule | hole pixels | beyond truth by > {100 * args.tolerance:.0f} % | "
              "overshoot volume (m³ per frame) |")
        print("|---|---|---|---|")
        for name, (count, over, volume) in rows.items():
            print(f"| {name} | {count} | {100 * over / count:.1f} % | {volume / n:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
