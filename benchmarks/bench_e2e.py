"""The end-to-end result bars (issue 5) on a list of synthetic sequences.

Each sequence is made, completed and evaluated exactly as the README's "Longer
sequences" section says::

    pdcmap synth --scene FAMILY --seed S --frames 300 --size 320x240 --out SEQ
    pdcmap complete SEQ --out COMP
    pdcmap evaluate SEQ --completion COMP --voxel-size 0.03 --out EVAL

then the bars are checked on its ``results.json``:

- ``RC`` correct free space >= 1.3x that of ``R``;
- ``RC`` incorrect free space <= 5 % of its correct free space, and below both
  ``RC-quadratic`` and ``RC-maxdepth``;
- ``RC`` mesh accuracy within 3x that of ``R``.

"Headroom" is the reference map's free space over ``R``'s correct free space, the most
any strategy can reach; "found" is the share of the free space that raw depth misses
which ``RC`` recovers. Steps already done (a sequence, its completion, its evaluation)
are kept, so an interrupted run continues where it stopped. ``--workers N`` runs N
sequences at a time, each with its share of the cores (numba / torch threads); the
table keeps the order of ``--sequences``. At 3 cm one sequence takes
about 3-8 minutes on the 2-core development machine. Usage::

    python benchmarks/bench_e2e.py --json out/bench/e2e.json            # the README's 15
    python benchmarks/bench_e2e.py --sequences hall:3000001,office:3000008 --checkpoint runs/x/model.pt \
        --out out/e2e_x
    python benchmarks/bench_e2e.py --workers 2 --json out/bench/e2e.json            # two at a time
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.evaluation.report import check_claims  # noqa: E402

#: The sequences of the README table (scene seeds outside every training split).
README_SEQUENCES = (
    "hall:3000001", "hall:3000018", "apartment:3000002", "apartment:3000017",
    "office:3000008", "office:3000013", "office:3000014", "office:3000015", "office:3000016",
    "living_room:3000003", "living_room:3000006", "kitchen:3000004", "kitchen:3000010",
    "bedroom:3000005", "bedroom:3000011",
)


def parse_sequences(text: str) -> list[tuple[str, int]]:
    """``"hall:3000001,office:3000008"`` -> ``[("hall", 3000001), ("office", 3000008)]``."""
    out = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        family, _, seed = item.partition(":")
        if not seed.isdigit():
            raise SystemExit(f"--sequences: expected FAMILY:SEED, got {item!r}")
        out.append((family, int(seed)))
    return out


def check_bars(results: dict) -> dict:
    """The issue's bars on one ``pdcmap evaluate`` results.json (as a dict), judged by
    :func:`pdcmap.evaluation.report.check_claims` (what ``evaluate`` and the demo print),
    plus the ratios of the README table."""
    s = results["strategies"]
    r, rc = s["R"], s["RC"]
    reference = results["reference"]["free_m3"]
    missed = max(reference - r["correct_free_m3"], 1e-12)
    passed = {c["claim"]: c["passed"] for c in check_claims(results)}
    return {
        "rc_over_r": rc["correct_free_m3"] / r["correct_free_m3"],
        "headroom": reference / r["correct_free_m3"],
        "found_share": (rc["correct_free_m3"] - r["correct_free_m3"]) / missed,
        "rc_incorrect_share": rc["incorrect_free_m3"] / rc["correct_free_m3"],
        "bar_more_free": passed.get("RC correct free space >= 1.3 x R", False),
        "bar_incorrect_share": passed.get("RC incorrect free space <= 5 % of its correct free space", False),
        "bar_incorrect_below_baselines": (passed.get("RC incorrect free space < RC-quadratic", False)
                                          and passed.get("RC incorrect free space < RC-maxdepth", False)),
        "bar_mesh": passed.get("RC mesh accuracy within 3 x R", False),
    }


def table_row(name: str, results: dict, bars: dict) -> str:
    s = results["strategies"]
    r, rc = s["R"], s["RC"]
    ratio = f"{bars['rc_over_r']:.2f}x"
    if bars["bar_more_free"]:
        ratio = f"**{ratio}**"
    return (f"| {name} | {bars['headroom']:.2f}x | {r['correct_free_m3']:.2f} / {r['incorrect_free_m3']:.3f} | "
            f"{rc['correct_free_m3']:.2f} / {rc['incorrect_free_m3']:.3f} | {ratio} | {100 * bars['found_share']:.0f} % | "
            f"{100 * bars['rc_incorrect_share']:.2f} % | {s['RC-quadratic']['incorrect_free_m3']:.2f} / "
            f"{s['RC-maxdepth']['incorrect_free_m3']:.2f} | {r['mesh_accuracy_m']:.3f} / {rc['mesh_accuracy_m']:.3f} |")


TABLE_HEADER = (
    "| sequence | headroom (reference / R) | R correct / incorrect (m³) | RC correct / incorrect (m³) | RC vs R "
    "| found | RC incorrect / correct | incorrect RC-quadratic / RC-maxdepth (m³) | mesh accuracy R / RC (m) |\n"
    "|---|---|---|---|---|---|---|---|---|"
)


def run(cmd: list[str], log: Path, env: dict[str, str] | None = None) -> None:
    """Run ``cmd``, its output appended to ``log``; SystemExit naming the log when it fails."""
    with open(log, "a") as fh:
        fh.write("$ " + " ".join(cmd) + "\n")
        fh.flush()
        rc = subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
    if rc:
        raise SystemExit(f"command failed (exit {rc}), see {log}: {' '.join(cmd)}")


def thread_env(workers: int) -> dict[str, str]:
    """The environment of one worker's commands: the machine's cores shared among the
    ``workers`` (numba, torch and BLAS threads), so parallel sequences do not oversubscribe."""
    env = dict(os.environ)
    if workers > 1:
        per = str(max(1, (os.cpu_count() or 1) // workers))
        for key in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            env[key] = per
    return env


def run_sequence(family: str, seed: int, args: argparse.Namespace, env: dict[str, str]) -> tuple[dict, dict]:
    """Make, complete and evaluate one sequence under ``args.out`` (steps already done are
    kept); its ``results.json`` as a dict and its bars (with ``seconds``)."""
    pdcmap = [sys.executable, "-m", "pdcmap"]
    folder = Path(args.out) / f"{family}_{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    seq, comp, ev, log = folder / "seq", folder / "completion", folder / "eval", folder / "bench_e2e.log"
    t0 = time.perf_counter()
    if not (seq / "meta.yaml").is_file():
        run(pdcmap + ["synth", "--scene", family, "--seed", str(seed), "--frames", str(args.frames),
                      "--size", args.size, "--out", str(seq), "--no-progress", "--overwrite"], log, env)
    complete = pdcmap + ["complete", str(seq), "--out", str(comp), "--no-progress"]
    run(complete + (["--checkpoint", args.checkpoint] if args.checkpoint else []), log, env)  # resumes / no-op
    if not (ev / "results.json").is_file():
        run(pdcmap + ["evaluate", str(seq), "--completion", str(comp), "--voxel-size", args.voxel_size,
                      "--out", str(ev), "--no-progress"], log, env)
    results = json.loads((ev / "results.json").read_text())
    bars = check_bars(results)
    bars["seconds"] = time.perf_counter() - t0
    return results, bars


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sequences", default=",".join(README_SEQUENCES), help="FAMILY:SEED,... (default: the README's)")
    parser.add_argument("--out", default="out/e2e", help="folder of the sequences, completions and evaluations")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--voxel-size", default="0.03")
    parser.add_argument("--checkpoint", default="", help="completion checkpoint (default: the shipped model); give it its own --out, since "
                             "finished completions and evaluations in --out are reused")
    parser.add_argument("--workers", type=int, default=1,
                        help="sequences run at the same time, each in its own processes with its share of the "
                             "cores (default 1)")
    parser.add_argument("--json", default="", help="write every sequence's bars here")
    args = parser.parse_args(argv)
    if args.workers < 1:
        raise SystemExit(f"--workers: expected at least 1, got {args.workers}")
    sequences = parse_sequences(args.sequences)
    env = thread_env(args.workers)
    done: dict[str, tuple[dict, dict]] = {}
    with ThreadPoolExecutor(max_workers=args.workers) as pool:  # threads wait on the commands' processes
        futures = {pool.submit(run_sequence, family, seed, args, env): f"{family}_{seed}" for family, seed in sequences}
        for future in as_completed(futures):
            name = futures[future]
            results, bars = done[name] = future.result()
            held = [k[4:] for k, v in bars.items() if k.startswith("bar_") and v]
            print(f"[e2e] {name}: RC {bars['rc_over_r']:.2f}x R, headroom {bars['headroom']:.2f}x, "
                  f"bars held: {', '.join(held) or 'none'} ({bars['seconds']:.0f} s)", flush=True)
    rows, report = [], {}
    for family, seed in sequences:  # the table in the order asked, however the workers finished
        name = f"{family}_{seed}"
        results, bars = done[name]
        report[name] = bars
        rows.append(table_row(f"{family.replace('_', ' ')} {seed}", results, bars))
    print("\n" + TABLE_HEADER + "\n" + "\n".join(rows))
    passing = sorted({n.rsplit("_", 1)[0] for n, b in report.items()
                      if all(v for k, v in b.items() if k.startswith("bar_"))})
    print(f"\nfamilies with a sequence that holds every bar: {', '.join(passing) or 'none'}")
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps({"sequences": report, "families_passing": passing}, indent=2))
        os.replace(tmp, path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
