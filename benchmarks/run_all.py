"""Run every benchmark of pdcmap and print their tables (``make bench``).

Each benchmark is its own script with its own options; this runner calls them in turn
with the settings that the README documents and collects their JSON output under
``out/bench/``: synthetic frames, occupancy mapping (synthetic frames and the TUM
fr3/teddy camera-rate case), depth completion and the end-to-end bars (``bench_e2e.py
--workers 2``, which resumes in ``out/bench/e2e``). Pass ``--quick`` for a short smoke
run, ``--only mapping,e2e`` for a subset.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

BENCHMARKS = {
    "synth": ["bench_synth.py"],
    "mapping": ["bench_mapping.py"],
    "completion": ["bench_completion.py"],
    "e2e": ["bench_e2e.py"],
}
#: Arguments every run gets; ``{out}`` is the --out folder. The end-to-end bars run two
#: sequences at a time and resume in their folder (an hour or more on 2 cores).
RUN_ARGS = {
    "e2e": ["--workers", "2", "--out", "{out}/e2e"],
}
QUICK_ARGS = {
    "synth": ["--repeats", "3"],
    "mapping": ["--frames", "40", "--resolutions", "0.02,0.0146", "--octomap-frames", "2", "--teddy-resolutions", "0.02"],
    "completion": ["--repeats", "5"],
    "e2e": ["--sequences", "hall:3000001,office:3000008", "--frames", "20", "--out", "{out}/e2e_quick"],
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", default=",".join(BENCHMARKS), help="comma-separated subset")
    parser.add_argument("--quick", action="store_true", help="short smoke run of each benchmark")
    parser.add_argument("--out", default="out/bench", help="folder for the JSON results")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    failed = []
    for name in args.only.split(","):
        script = HERE / BENCHMARKS[name][0]
        if not script.exists():
            print(f"[bench] {name}: {script.name} not found, skipped")
            continue
        cmd = [sys.executable, str(script), "--json", str(out / f"{name}.json")]
        extra = RUN_ARGS.get(name, []) + (QUICK_ARGS[name] if args.quick else [])
        cmd += [a.format(out=out) for a in extra]  # a later --out (quick) wins
        print(f"\n[bench] {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd)
        print(f"[bench] {name}: exit {rc} after {time.perf_counter() - t0:.0f} s", flush=True)
        if rc:
            failed.append(name)
    if failed:
        print(f"[bench] failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
