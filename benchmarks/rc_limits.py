"""How much of RC's shortfall is the completion and how much the free-only margin?

Re-maps one evaluated synthetic sequence with ``RC`` only, against the reference map that
``pdcmap evaluate`` saved (``EVAL/maps/reference.pdcmap``), for:

- ``network``: the completion as given, the default fusion (``bounded`` since 2026-12-24;
  the README's figures from before are ``margin``'s);
- ``network, margin 0``: the same with the paper's free-only rule (no margin);
- ``oracle``: ground-truth depth wherever the network completed a pixel, with the
  network's own sigma (so the same pixels are free-space-only), the default fusion;
- ``oracle, margin 0``: the same without the margin.

The oracle rows bound what a better depth estimate could give under the same sigma.
``--by-cause`` adds one row per hole cause of the synthetic sensor model (range,
material, grazing, shadow, edge): the completion kept only in the holes of that cause, so
that each row's gain over R and its incorrect free space show where RC's free space and
its errors come from (on office 3000008 the range holes give most of both; on the demo
hall the material holes -- mirrors and glass, whose colour shows a reflection or the room
behind -- give 1.7 m³ of incorrect free space for 10 m³ of correct, the range holes 1.3
for 29). ``--margins 0.75,1.5``
adds rows with other free-only margins. About half a minute per row at 3 cm. Usage::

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

from pdcmap.completion.sources import CompletedFolder  # noqa: E402
from pdcmap.data.frame import HOLE_CAUSES  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.evaluation.compare import compare_free_space  # noqa: E402
from pdcmap.evaluation.fusion import FusionConfig  # noqa: E402
from pdcmap.evaluation.map_setup import build_map_config  # noqa: E402
from pdcmap.evaluation.runner import map_sequence  # noqa: E402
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


class CauseOnly(CompletedFolder):
    """The completion only in the holes whose synthetic cause is ``cause`` (a ``HOLE_*`` code)."""

    def __init__(self, path: str | Path, cause: int) -> None:
        super().__init__(path)
        self.cause = int(cause)
        self.description += f" ({HOLE_CAUSES[self.cause]} holes only)"

    def complete(self, index: int, frame) -> tuple[np.ndarray, np.ndarray]:
        depth, sigma = super().complete(index, frame)
        if frame.hole_cause is None:
            raise SystemExit(f"frame {index} has no hole causes: --by-cause needs a synthetic sequence")
        keep = frame.hole_cause == self.cause
        return np.where(keep, depth, 0).astype(np.float32), np.where(keep, sigma, 0).astype(np.float32)


def _margins(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--margins takes comma-separated numbers, got {text!r}") from None
    if any(not np.isfinite(v) or v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"margins must be finite and >= 0, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequence")
    parser.add_argument("completion")
    parser.add_argument("reference", help="reference map saved by pdcmap evaluate")
    parser.add_argument("--voxel-size", type=float, default=0.03)
    parser.add_argument("--preset", default="interiornet")
    parser.add_argument("--by-cause", action="store_true", help="add one row per hole cause")
    parser.add_argument("--margins", type=_margins, default=[], metavar="K,K",
                        help="add rows with these free-only margins (sigmas)")
    args = parser.parse_args(argv)
    seq = open_sequence(args.sequence)
    ref = OccupancyMap.load(args.reference)
    config = build_map_config(seq, args.preset, voxel_size=args.voxel_size, origin=tuple(ref.config.origin))
    rows = [("network", CompletedFolder, FusionConfig()),
            ("network, margin 0", CompletedFolder, FusionConfig(free_only_margin_sigmas=0.0)),
            ("oracle", OracleDepth, FusionConfig()),
            ("oracle, margin 0", OracleDepth, FusionConfig(free_only_margin_sigmas=0.0))]
    rows += [(f"network, margin {k:g}", CompletedFolder, FusionConfig(free_only_margin_sigmas=k)) for k in args.margins]
    if args.by_cause:
        rows += [(f"network, {name} holes only", lambda path, c=code: CauseOnly(path, c), FusionConfig())
                 for code, name in HOLE_CAUSES.items() if name != "no_surface"]
    print(f"reference free space {compare_free_space(ref, ref).reference_free_m3:.2f} m³")
    print("| RC variant | correct (m³) | incorrect (m³) | time (s) |\n|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        raw = map_sequence(seq, "R", config, Path(tmp) / "R", progress=False)
        c = compare_free_space(raw.maps["R"], ref)
        print(f"| R (raw depth, for comparison) | {c.correct_free_m3:.2f} | {c.incorrect_free_m3:.3f} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)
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
