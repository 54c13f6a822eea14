"""How much of RC's shortfall is the completion and how much the free-only margin?

Re-maps one evaluated synthetic sequence with ``RC`` only, against the reference map that
``pdcmap evaluate`` saved (``EVAL/maps/reference.pdcmap``), for:

- ``network``: the completion as given, the default fusion;
- ``network, margin 0``: the same with the paper's free-only rule (no margin);
- ``oracle``: ground-truth depth wherever the network completed a pixel, with the
  network's own sigma (so the same pixels are free-space-only), the default fusion;
- ``oracle, margin 0``: the same without the margin.

The oracle rows bound what a better depth estimate could give under the same sigma.
About half a minute per row at 3 cm. Usage::

    python benchmarks/rc_limits.py out/e2e/office_3000008/seq out/e2e/office_3000008/completion \\
        out/e2e/office_3000008/eval/maps/reference.pdcmap
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.evaluation.compare import compare_free_space  # noqa: E402
from pdcmap.evaluation.fusion import FusionConfig  # noqa: E402
from pdcmap.evaluation.runner import CompletedFolder, build_map_config, map_sequence  # noqa: E402
from pdcmap.mapping.occupancy_map import OccupancyMap  # noqa: E402


class OracleDepth(CompletedFolder):
    """Ground-truth depth where the completion has a pixel; the completion's sigma."""

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self.description += " (ground-truth depth)"

    def complete(self, index: int, frame) -> tuple[np.ndarray, np.ndarray]:
        depth, sigma = super().complete(index, frame)
        if frame.depth_gt is None:
            raise SystemExit(f"frame {index} has no ground-truth depth: the oracle needs a synthetic sequence")
        return np.where(depth > 0, frame.depth_gt, 0).astype(np.float32), sigma


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequence")
    parser.add_argument("completion")
    parser.add_argument("reference", help="reference map saved by pdcmap evaluate")
    parser.add_argument("--voxel-size", type=float, default=0.03)
    parser.add_argument("--preset", default="interiornet")
    args = parser.parse_args(argv)
    seq = open_sequence(args.sequence)
    ref = OccupancyMap.load(args.reference)
    config = build_map_config(seq, args.preset, voxel_size=args.voxel_size, origin=tuple(ref.config.origin))
    rows = [("network", CompletedFolder, FusionConfig()),
            ("network, margin 0", CompletedFolder, FusionConfig(free_only_margin_sigmas=0.0)),
            ("oracle", OracleDepth, FusionConfig()),
            ("oracle, margin 0", OracleDepth, FusionConfig(free_only_margin_sigmas=0.0))]
    print(f"reference free space {compare_free_space(ref, ref).reference_free_m3:.2f} m³")
    print("| RC variant | correct (m³) | incorrect (m³) | time (s) |\n|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, source, fusion) in enumerate(rows):
            t0 = time.perf_counter()
            result = map_sequence(seq, "RC", config, Path(tmp) / str(i), completion=source(args.completion),
                                  fusion=fusion, progress=False)
            c = compare_free_space(result.maps["RC"], ref)
            print(f"| {name} | {c.correct_free_m3:.2f} | {c.incorrect_free_m3:.3f} | {time.perf_counter() - t0:.0f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
