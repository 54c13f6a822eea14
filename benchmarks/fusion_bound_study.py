"""Would bounding completion evidence (kept apart from sensor evidence) cut RC's false free space?

A study for issue 13, run before changing the map: it emulates "completion evidence as one
correlated source" with two maps and combines them on dense grids, so no kernel changes
are needed. Per frame (InteriorNet preset by default):

- ``GT``: the reference map (ground-truth depth), ``S``: raw depth only (= ``R``);
- ``RC sum, margin m``: today's ``RC`` (every observation summed), free-only margin m;
- ``C_K``: only the *completed* pixels of RC's fused frame (same free-only mask and
  margin, stopped at ``S``'s surfaces), in a map whose weight cap is K: its log-odds then
  saturate at K times the recent mean update, the equivalent of K observations.

Combination rules, scored against ``GT`` with DESIGN §3.7's thresholds:

- ``apart``: o = o_S where the sensor observed the voxel, else o_C (the sensor overrides);
- ``add``: o = o_S + o_C, except o_S where the sensor holds the voxel occupied.

Incorrect free space is split by the reference's state (occupied / never observed) and by
the sensor map's (occupied / never observed). Usage::

    python benchmarks/fusion_bound_study.py SEQ COMP --caps 4,6,8 --margins 0,1

where COMP is a ``pdcmap complete`` folder of SEQ. About 3 s per frame for the default
rows at 3 cm, 320x240.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.sources import CompletedFolder  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.evaluation.compare import FREE_PROB_EVALUATED, FREE_PROB_REFERENCE, prob_to_log_odds  # noqa: E402
from pdcmap.evaluation.frame_fusion import integrate_fused  # noqa: E402
from pdcmap.evaluation.fusion import FusedFrame, FusionConfig, fuse, stop_at_surfaces, valid_depth_mask  # noqa: E402
from pdcmap.evaluation.map_setup import build_map_config  # noqa: E402
from pdcmap.mapping import OccupancyMap  # noqa: E402


def completed_part(fused: FusedFrame, hole: np.ndarray) -> FusedFrame:
    """The completed pixels (``hole``) of a fused RC frame; raw pixels dropped."""
    free_only = fused.free_only & hole if fused.free_only is not None else None
    return FusedFrame(depth=np.where(hole, fused.depth, 0).astype(np.float32),
                      sigma=np.where(hole, fused.sigma, 0).astype(np.float32), free_only=free_only)


def stop_at_sensor_surfaces(fused: FusedFrame, sensor_map: OccupancyMap, T_WC, intrinsics,
                            fusion: FusionConfig) -> FusedFrame:
    """Free-only pixels stopped at the sensor map's surfaces, one ray per pixel (the
    library's ``integrate_fused`` stops at the surfaces of the map it integrates into)."""
    if fused.free_only is None or not fused.free_only.any():
        return fused
    hits = sensor_map.first_occupied_depth(T_WC, intrinsics, fused.free_only, np.where(fused.free_only, fused.depth, 0),
                                           fusion.known_surface_log_odds)
    return stop_at_surfaces(fused, hits, sensor_map.config.sensor, sensor_map.voxel_size)


def score(o, observed, ref_o, ref_observed, s_o, s_observed, voxel_m3) -> dict[str, float]:
    """Correct / incorrect free volume (m³) of a combined grid, incorrect split by cause."""
    ref_free = ref_observed & (ref_o < prob_to_log_odds(FREE_PROB_REFERENCE))
    free = observed & (o < prob_to_log_odds(FREE_PROB_EVALUATED))
    wrong = free & ~ref_free
    m3 = lambda mask: float(mask.sum() * voxel_m3)  # noqa: E731
    return {"correct_m3": m3(free & ref_free), "incorrect_m3": m3(wrong),
            "incorrect_reference_occupied_m3": m3(wrong & ref_observed & (ref_o > 0)),
            "incorrect_reference_unknown_m3": m3(wrong & ~ref_observed),
            "incorrect_sensor_occupied_m3": m3(wrong & s_observed & (s_o > 0)),
            "incorrect_sensor_unobserved_m3": m3(wrong & ~s_observed)}


def _numbers(kind):
    def parse(text: str):
        try:
            return [kind(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"comma-separated numbers expected, got {text!r}") from None
    return parse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequence")
    parser.add_argument("completion", help="a `pdcmap complete` folder of the sequence")
    parser.add_argument("--caps", type=_numbers(int), default=[4, 6, 8], help="weight caps K (1..255)")
    parser.add_argument("--margins", type=_numbers(float), default=[0.0, 1.0], help="free-only margins (sigmas)")
    parser.add_argument("--voxel-size", type=float, default=0.03)
    parser.add_argument("--preset", default="interiornet")
    parser.add_argument("--frames", type=int, help="the first N frames only")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)
    seq = open_sequence(args.sequence)
    if args.frames:
        seq = seq.first(args.frames)
    completion = CompletedFolder(args.completion)
    completion.check(seq)
    config = build_map_config(seq, args.preset, voxel_size=args.voxel_size)
    sensor = config.sensor
    maps = {"GT": OccupancyMap(config), "S": OccupancyMap(config)}
    fusions = {m: FusionConfig(free_only_margin_sigmas=m) for m in args.margins}
    for m in args.margins:
        maps[("RC", m)] = OccupancyMap(config)
        for k in args.caps:
            maps[(k, m)] = OccupancyMap(replace(config, sensor=replace(sensor, weight_max=k)))
    for i in tqdm(range(len(seq)), desc="frames"):
        f = seq[i]
        maps["GT"].integrate(f.depth_gt, f.T_WC, f.intrinsics)
        raw = np.where(valid_depth_mask(f.depth), f.depth, 0).astype(np.float32)
        maps["S"].integrate(raw, f.T_WC, f.intrinsics)
        if not (raw > 0).any():
            continue
        depth_c, sigma_c = completion.complete(i, f)
        for m, fusion in fusions.items():
            fused = fuse("RC", f.depth, depth_c, sigma_c, sensor=sensor, config=fusion)
            integrate_fused(maps[("RC", m)], fused, f.T_WC, f.intrinsics, fusion)
            part = stop_at_sensor_surfaces(completed_part(fused, raw <= 0), maps["S"], f.T_WC, f.intrinsics,
                                           fusion)
            for k in args.caps:
                maps[(k, m)].integrate(part.depth, f.T_WC, f.intrinsics, sigma=part.sigma, free_only=part.free_only)
    bounds = [b for b in (mp.observed_bounds() for mp in maps.values()) if b]
    lo, hi = np.min([b[0] for b in bounds], 0), np.max([b[1] for b in bounds], 0)
    grids = {key: mp.dense_grid(lo, hi)[:2] for key, mp in maps.items()}
    ref, s = grids["GT"], grids["S"]
    voxel_m3 = config.voxel_size ** 3
    common = (*ref, *s, voxel_m3)
    rows = [{"rule": "R", **score(*s, *common)}]
    for m in args.margins:
        rows.append({"rule": f"RC sum, margin {m:g}", **score(*grids[("RC", m)], *common)})
        for k in args.caps:
            o_c, obs_c = grids[(k, m)]
            apart = np.where(s[1], s[0], o_c)
            add = np.where(s[0] > 0, s[0], s[0] + o_c)
            rows.append({"rule": f"apart K={k}, margin {m:g}", **score(apart, s[1] | obs_c, *common)})
            rows.append({"rule": f"add K={k}, margin {m:g}", **score(add, s[1] | obs_c, *common)})
    r_correct = rows[0]["correct_m3"]
    ref_free = float((ref[1] & (ref[0] < prob_to_log_odds(FREE_PROB_REFERENCE))).sum() * voxel_m3)
    print(f"reference free space {ref_free:.2f} m³, headroom {ref_free / r_correct:.2f}x")
    print("| rule | correct (m³) | incorrect (m³) | vs R | found | incorrect / correct | incorrect where "
          "the sensor never looked (m³) |\n|---|---|---|---|---|---|---|")
    for r in rows:
        found = (r["correct_m3"] - r_correct) / max(ref_free - r_correct, 1e-9)
        print(f"| {r['rule']} | {r['correct_m3']:.2f} | {r['incorrect_m3']:.3f} | {r['correct_m3'] / r_correct:.3f}x "
              f"| {100 * found:.0f} % | {100 * r['incorrect_m3'] / max(r['correct_m3'], 1e-9):.2f} % "
              f"| {r['incorrect_sensor_unobserved_m3']:.3f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"reference_free_m3": ref_free, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
