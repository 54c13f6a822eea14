"""Speed of the synthetic generator: frames/s of rendering + sensor degradation.

For each image size, several scene families are generated (scene, trajectory, textures
and all shadow maps: the one-off setup, timed separately); then frames are produced
exactly as ``pdcmap synth`` does (render, projector shadows, degradation), without
writing PNGs. A frame rate is the median over ``--repeats`` runs of ``--frames`` frames
per family; the families run interleaved (round robin) so that a busy machine slows them
alike. As a peer in the same run, the time of the bare Embree primary-ray cast of one
frame is reported too (the floor of any ray-cast renderer here).

Targets (issue 2): >= 10 frames/s at 320x256 and >= 3 frames/s at 640x480 on the
2-core development machine. Usage::

    python benchmarks/bench_synth.py --json out/bench/synth.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap._open3d import open3d  # noqa: E402
from pdcmap.data.render import Renderer  # noqa: E402
from pdcmap.data.synth import _STREAM_FRAME, SynthConfig, _prepare, _seed_sequence, render_frame  # noqa: E402

TARGETS = {(320, 256): 10.0, (640, 480): 3.0}


def parse_size(text: str) -> tuple[int, int]:
    w, h = (int(x) for x in text.lower().split("x"))
    return w, h


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="320x256,640x480")
    parser.add_argument("--families", default="apartment,hall,living_room")
    parser.add_argument("--frames", type=int, default=10, help="frames per timed run")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per family and size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the results as JSON here")
    args = parser.parse_args(argv)

    families = args.families.split(",")
    results = {"benchmark": "synth", "machine": platform.processor() or platform.machine(),
               "cpus": os.cpu_count(), "frames_per_run": args.frames, "repeats": args.repeats, "sizes": []}
    ok = True
    for size in [parse_size(s) for s in args.sizes.split(",")]:
        cfg = SynthConfig(width=size[0], height=size[1])
        n_total = args.frames * args.repeats + 1
        setups, runners = {}, {}
        for fam in families:
            t = time.perf_counter()
            scene, traj = _prepare(fam, args.seed, n_total, cfg)
            renderer = Renderer(scene, cfg.render)
            renderer.prepare_shadow_maps()
            setups[fam] = time.perf_counter() - t
            runners[fam] = (renderer, traj)

        def run(fam: str, start: int) -> float:
            renderer, traj = runners[fam]
            t = time.perf_counter()
            for k in range(start, start + args.frames):
                rng = np.random.default_rng(_seed_sequence(fam, args.seed, _STREAM_FRAME, k))
                render_frame(renderer, traj.poses[k], cfg.intrinsics, rng, cfg.degradation, traj.timestamps[k], k)
            return (time.perf_counter() - t) / args.frames

        def bare_cast(fam: str, k: int) -> float:
            renderer, traj = runners[fam]
            T = traj.poses[k]
            dirs = renderer.directions(cfg.intrinsics) @ T[:3, :3].T
            rays = np.concatenate([np.broadcast_to(T[:3, 3], dirs.shape), dirs], axis=1).astype(np.float32)
            tensor = open3d().core.Tensor(rays)
            t = time.perf_counter()
            renderer._full.cast_rays(tensor)
            return time.perf_counter() - t

        for fam in families:  # warm-up (JIT compilation, caches)
            run(fam, 0) if args.frames == 1 else render_frame(runners[fam][0], runners[fam][1].poses[0], cfg.intrinsics,
                                                              np.random.default_rng(0), cfg.degradation)
        per_frame = {fam: [] for fam in families}
        cast = []
        for r in range(args.repeats):
            for fam in families:
                per_frame[fam].append(run(fam, 1 + r * args.frames))
                cast.append(bare_cast(fam, 1 + r * args.frames))
        all_runs = [x for v in per_frame.values() for x in v]
        fps = 1.0 / statistics.median(all_runs)
        target = TARGETS.get(size)
        entry = {
            "size": f"{size[0]}x{size[1]}",
            "frames_per_s": round(fps, 2),
            "ms_per_frame_median": round(1000 * statistics.median(all_runs), 1),
            "ms_per_frame_min": round(1000 * min(all_runs), 1),
            "per_family_frames_per_s": {f: round(1.0 / statistics.median(v), 2) for f, v in per_frame.items()},
            "setup_s": {f: round(v, 2) for f, v in setups.items()},
            "peer_bare_primary_cast_ms": round(1000 * statistics.median(cast), 1),
            "target_frames_per_s": target,
            "meets_target": None if target is None else bool(fps >= target),
        }
        results["sizes"].append(entry)
        if target is not None and fps < target:
            ok = False
        print(f"{entry['size']:>8}: {fps:6.2f} frames/s (median {entry['ms_per_frame_median']} ms/frame, "
              f"best {entry['ms_per_frame_min']} ms; target {target}; per family "
              f"{entry['per_family_frames_per_s']}; bare primary cast {entry['peer_bare_primary_cast_ms']} ms; "
              f"setup {entry['setup_s']} s)", flush=True)
    results["all_targets_met"] = ok
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
