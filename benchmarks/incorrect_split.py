"""Where the maps' false free space lies in the reference: occupied, or never observed (issue 13).

DESIGN §3.7 counts as incorrect every voxel free in an evaluated map but not free in the
reference, "occupied or unknown there". For each map of a ``pdcmap evaluate`` output
folder this prints the split (:func:`pdcmap.evaluation.compare.free_space_breakdown`):
space the reference holds occupied (a surface the map carved through), space it
observed without calling it free, and space it never observed (behind surfaces that no
ground-truth ray reached: inside furniture, behind walls, beyond glass, where
ground-truth depth stops). Usage::

    python benchmarks/incorrect_split.py EVAL [EVAL ...] [--maps RC,R]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.evaluation.compare import free_space_breakdown  # noqa: E402
from pdcmap.mapping.occupancy_map import OccupancyMap  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("evaluations", nargs="+", help="`pdcmap evaluate` output folders (holding maps/)")
    ap.add_argument("--maps", default="RC,R", help="comma-separated strategies to split")
    args = ap.parse_args()
    print("| evaluation | map | correct (m³) | incorrect (m³) | in occupied | observed, not free | never observed |")
    print("|---|---|---|---|---|---|---|")
    for folder in args.evaluations:
        maps = Path(folder) / "maps"
        reference = OccupancyMap.load(maps / "reference.pdcmap")
        for name in args.maps.split(","):
            b = free_space_breakdown(OccupancyMap.load(maps / f"{name}.pdcmap"), reference)
            incorrect = b.free_in_occupied_m3 + b.free_in_uncertain_m3 + b.free_in_unknown_m3
            print(f"| {Path(folder).parent.name}/{Path(folder).name} | {name} | {b.correct_free_m3:.2f} | "
                  f"{incorrect:.3f} | {b.free_in_occupied_m3:.3f} | {b.free_in_uncertain_m3:.3f} | "
                  f"{b.free_in_unknown_m3:.3f} |", flush=True)


if __name__ == "__main__":
    main()
