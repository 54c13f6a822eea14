"""Time per frame of completion methods that need the camera (``geometry``, ``hybrid``).

Issue 12's budget is at most 200 ms per 320x240 frame on 2 cores for the whole pipeline.
The machine is shared, so all methods run on the same frames in the same process,
alternating, and the report gives medians and the load average. The hybrid runs the
geometry method and the network on each frame, so it costs about their sum. Threads are
whatever the environment sets (the issue's numbers: ``OMP_NUM_THREADS=1
NUMBA_NUM_THREADS=1``; torch's threads follow ``OMP_NUM_THREADS``). Usage::

    python benchmarks/bench_geometry.py SEQ [SEQ ...] --stride 10 [--repeats 3] [--json OUT]
    python benchmarks/bench_geometry.py SEQ [SEQ ...] --stride 20 --methods hybrid,geometry,network,nearest
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _host import host_info, probe_text, speed_probe_ms  # noqa: E402

from pdcmap.completion.methods import complete_frame, load_method  # noqa: E402
from pdcmap.data.open import open_sequence  # noqa: E402
from pdcmap.io_utils import atomic_write_bytes  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequences", nargs="+")
    parser.add_argument("--stride", type=int, default=10)
    parser.add_argument("--methods", default="geometry,nearest",
                        help="comma-separated method names (default geometry,nearest)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per frame and method")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    frames = []
    for path in args.sequences:
        seq = open_sequence(path)
        frames += [seq[i] for i in range(0, len(seq), args.stride)]
    methods = {name: load_method(name) for name in filter(None, (s.strip() for s in args.methods.split(",")))}
    f = frames[0]
    for name, method in methods.items():  # warm up (kernels, torch)
        complete_frame(method, f.rgb, f.depth, f.intrinsics, f.T_WC, name)
    times: dict[str, list[float]] = {name: [] for name in methods}
    load_before = os.getloadavg()
    probe_before = speed_probe_ms()
    for f in frames:
        for _ in range(args.repeats):
            for name, method in methods.items():
                t0 = time.perf_counter()
                complete_frame(method, f.rgb, f.depth, f.intrinsics, f.T_WC, name)
                times[name].append(time.perf_counter() - t0)
    load_after = os.getloadavg()
    probe_after = speed_probe_ms()
    size = "x".join(str(v) for v in reversed(frames[0].depth.shape))
    results = {"frames": len(frames), "size": size, "load_1min": [load_before[0], load_after[0]],
               "threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")},
               "machine": host_info(), "probe_ms": [probe_before, probe_after]}
    print(f"{len(frames)} frames ({size}), {args.repeats} runs each; load {load_before[0]:.1f} -> {load_after[0]:.1f}; "
          + probe_text(probe_before, probe_after))
    print("| method | median ms/frame | 90 % ms/frame |")
    print("|---|---|---|")
    for name, values in times.items():
        ms = 1000 * np.asarray(values)
        results[name] = {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90))}
        print(f"| {name} | {np.median(ms):.0f} | {np.percentile(ms, 90):.0f} |")
    if args.json:
        atomic_write_bytes(args.json, json.dumps(results, indent=1).encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
