"""The fusion rules by name on one synthetic sequence, with the real integrator (issue 13).

Maps the reference (ground-truth depth), ``R`` and ``RC`` under each rule of
``--rules`` in one pass over the sequence, through the library's own per-frame path
(:func:`~pdcmap.evaluation.frame_fusion.fused_inputs` and ``integrate_fused``), so every
map sees the same frames under the same load. Scores correct / incorrect free space with
DESIGN §3.7's thresholds (:func:`~pdcmap.evaluation.compare.compare_free_space`), and
reports per rule the median integration time per frame (``OccupancyMap.integrate``
alone, not the known-surface ray cast) and the map's live memory, so that ``paper``
(no cap) and ``bounded, margin 0`` (the same inputs, the cap on) compare the cost of the
per-voxel count. A rule is ``NAME`` or ``bounded:K:MARGIN``, with the range floor
(``FusionConfig.range_floor``, the default) unless it ends in ``:nofloor``. Usage::

    python benchmarks/fusion_rules.py SEQ COMP --voxel-size 0.03 --json out.json

where COMP is a ``pdcmap complete`` folder of SEQ. About 1.5 s per frame for the default
rows at 3 cm, 320x240, on two shared cores.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.sources import CompletedFolder  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.evaluation.compare import compare_free_space  # noqa: E402
from pdcmap.evaluation.frame_fusion import GROUND_TRUTH, fused_inputs, integrate_fused, range_floor_source  # noqa: E402
from pdcmap.evaluation.fusion import FusionConfig, map_config_for_fusion  # noqa: E402
from pdcmap.evaluation.map_setup import build_map_config  # noqa: E402
from pdcmap.io_utils import atomic_write_text  # noqa: E402
from pdcmap.mapping import OccupancyMap  # noqa: E402

DEFAULT_RULES = "paper,margin,bounded:4:0,bounded:6:0,bounded:8:0,bounded:6:0.5"


def parse_rule(text: str) -> FusionConfig:
    """``paper``, ``margin`` (1 sigma) or ``bounded:K:MARGIN[:nofloor]`` as a FusionConfig."""
    parts = text.strip().split(":")
    floor = parts[-1] != "nofloor"
    if not floor:
        parts = parts[:-1]
    try:
        if parts[0] == "bounded" and len(parts) == 3:
            return FusionConfig(rule="bounded", free_only_cap=int(parts[1]), free_only_margin_sigmas=float(parts[2]),
                                range_floor=floor)
        if len(parts) == 1:
            return FusionConfig(rule=parts[0])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"bad rule {text!r}: {exc}") from None
    raise argparse.ArgumentTypeError(f"bad rule {text!r}: expected paper, margin or bounded:K:MARGIN[:nofloor]")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequence")
    parser.add_argument("completion", help="a `pdcmap complete` folder of the sequence")
    parser.add_argument("--rules", default=DEFAULT_RULES, help=f"comma-separated (default {DEFAULT_RULES})")
    parser.add_argument("--voxel-size", type=float, default=0.03)
    parser.add_argument("--preset", default="interiornet")
    parser.add_argument("--frames", type=int, help="the first N frames only")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)
    names = [r.strip() for r in args.rules.split(",") if r.strip()]
    rules = {name: parse_rule(name) for name in names}
    seq = open_sequence(args.sequence)
    if args.frames:
        seq = seq.first(args.frames)
    completion = CompletedFolder(args.completion)
    completion.check(seq)
    base = build_map_config(seq, args.preset, voxel_size=args.voxel_size)
    plain = FusionConfig()
    tracks = {GROUND_TRUTH: ("GT", plain), "R": ("R", plain)}
    tracks.update({name: ("RC", fusion) for name, fusion in rules.items()})
    # The reference and R feed no free-space-only pixels: no count per cell (cap 0).
    maps = {key: OccupancyMap(map_config_for_fusion(base, fusion, strategy))
            for key, (strategy, fusion) in tracks.items()}
    seconds = {key: [] for key in rules}
    # One classifier (the default one, as parse_rule's rules have) serves every rule with the floor.
    floored = [fusion for fusion in rules.values() if fusion.range_floor_enabled]
    beyond_range = range_floor_source(floored[0], ["RC"], completion) if floored else None
    t0 = time.perf_counter()
    for i in tqdm(range(len(seq)), desc="frames"):
        f = seq[i]
        for key, (strategy, fusion) in tracks.items():
            m = maps[key]
            fused = fused_inputs(strategy, f, i, base.sensor, completion, fusion, seq, beyond_range)
            m.timings = {}
            integrate_fused(m, fused, f.T_WC, f.intrinsics, fusion)
            if key in seconds:
                seconds[key].append(sum(wall for wall, _ in m.timings.values()))
    elapsed = time.perf_counter() - t0
    ref = maps[GROUND_TRUTH]
    r = compare_free_space(maps["R"], ref)
    rows = [{"rule": "R", **r.as_dict()}]
    for key, fusion in rules.items():
        c = compare_free_space(maps[key], ref)
        rows.append({"rule": key, **c.as_dict(), "integrate_ms_median": 1e3 * float(np.median(seconds[key])),
                     "memory_live_mib": maps[key].memory_bytes(live=True) / 2 ** 20,
                     "blocks": maps[key].n_blocks, "nodes": maps[key].n_nodes})
    headroom = r.reference_free_m3 / r.correct_free_m3
    print(f"{seq.name}: {len(seq)} frames in {elapsed:.0f} s; reference free space {r.reference_free_m3:.2f} m³, "
          f"headroom {headroom:.2f}x")
    print("| rule | correct (m³) | incorrect (m³) | vs R | found | incorrect / correct | integrate (ms, median) "
          "| live memory (MiB) | blocks |\n|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        found = (row["correct_free_m3"] - r.correct_free_m3) / max(r.reference_free_m3 - r.correct_free_m3, 1e-9)
        extra = (f"{row['integrate_ms_median']:.1f} | {row['memory_live_mib']:.1f} | {row['blocks']}"
                 if "blocks" in row else "- | - | -")
        print(f"| {row['rule']} | {row['correct_free_m3']:.2f} | {row['incorrect_free_m3']:.3f} "
              f"| {row['correct_free_m3'] / r.correct_free_m3:.3f}x | {100 * found:.0f} % "
              f"| {100 * row['incorrect_free_m3'] / max(row['correct_free_m3'], 1e-9):.2f} % | {extra} |")
    if args.json:
        atomic_write_text(args.json, json.dumps({"sequence": str(seq.name), "frames": len(seq),
                                                 "voxel_size": args.voxel_size, "elapsed_s": elapsed,
                                                 "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
