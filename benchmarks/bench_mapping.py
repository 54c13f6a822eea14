"""Speed and memory of the occupancy map (issue 3), against OctoMap.

Input: a synthetic 640x480 sequence of a room of about 7 x 7 x 3 m
(``pdcmap.data.synth.generate_sequence("office", seed)``, raw degraded depth), made
once per run and kept in a temporary file. For each voxel size a fresh process maps the
frames (so that its peak RSS is the map's) and reports median / p90 wall ms per
``integrate`` call, CPU ms (all threads), the stage split, peak RSS, map memory and the
final free / occupied volume. Then:

- memory growth: the same room mapped for ``--growth-frames`` frames, with RSS, map
  memory and observed volume at the half-way point and at the end;
- OctoMap (pyoctomap, the ``bench`` extra) inserts the same frames' point clouds at the
  OctoMap resolution for ``--octomap-frames`` frames; the speed ratio is against our
  median at that resolution from this run;
- real data, the standard camera-rate case (issue 16): the 95 640x480 frames of TUM
  fr3/teddy (``../shared/data/real``), raw depth (strategy R) with the paper's TUM sensor
  preset, the cube centred on the cameras as ``pdcmap map --preset tum`` places it, at
  ``--teddy-resolutions`` (targets: 33 ms median at 2 cm, 50 ms at 1.46 cm with 2
  threads on a quiet machine), with the same figures and the stage split. Skipped when
  the data is absent (``--teddy-resolutions ""`` skips it too).

The machine is shared: wall times depend on what else runs, so the load average is
reported with them and CPU time per frame is given too. Usage::

    python benchmarks/bench_mapping.py --frames 200 --resolutions 0.0146,0.02,0.01 \\
        --octomap-frames 20 --json out/bench/mapping.json
    python benchmarks/bench_mapping.py --frames 0 --growth-frames 0 --octomap-frames 0   # teddy only

``--save-maps DIR`` also saves the teddy maps and prints their SHA-256: run it on two
versions and ``cmp`` the files to check that a speed-up left the maps unchanged.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _host import host_info, probe_text, speed_probe_ms  # noqa: E402

WIDTH, HEIGHT = 640, 480
INTRINSICS = (525.0, 525.0, 319.5, 239.5)
TARGETS_MS = {0.0146: 100.0, 0.02: 60.0}
RSS_TARGET_MB = 1536.0
TEDDY = ROOT.parent / "shared" / "data" / "real" / "rgbd_dataset_freiburg3_teddy"
TEDDY_TARGETS_MS = {0.0146: 50.0, 0.02: 33.0}


# ------------------------------------------------------------------ the sequence

def make_sequence(n_frames: int, scene: str, seed: int, out_dir: Path) -> dict:
    """Render ``n_frames`` into ``out_dir`` (depth float32 raw, poses .npy); metadata."""
    depth_path = out_dir / "depth.f32"
    poses = np.empty((n_frames, 4, 4))
    t0 = time.perf_counter()
    source = "pdcmap.data.synth"
    try:
        from pdcmap.data.synth import SynthConfig, generate_sequence

        scene_obj, frames = generate_sequence(scene, seed, n_frames, SynthConfig(width=WIDTH, height=HEIGHT))
        lo, hi = np.asarray(scene_obj.bounds, dtype=np.float64)
        with open(depth_path, "wb") as fh:
            for i, frame in enumerate(frames):
                np.ascontiguousarray(frame.depth, dtype=np.float32).tofile(fh)
                poses[i] = frame.T_WC
                if (i + 1) % 50 == 0:
                    print(f"  rendered {i + 1}/{n_frames} frames", flush=True)
    except ImportError:
        source = "analytic box room (pdcmap.data.synth unavailable)"
        lo, hi = np.zeros(3), np.array([8.0, 6.0, 3.0])
        _analytic_room(n_frames, depth_path, poses, lo, hi)
    np.save(out_dir / "poses.npy", poses)
    return {"source": source, "scene": scene, "seed": seed, "frames": n_frames, "bounds": [lo.tolist(), hi.tolist()],
            "render_s": round(time.perf_counter() - t0, 1), "depth": str(depth_path),
            "poses": str(out_dir / "poses.npy")}


def _analytic_room(n_frames, depth_path, poses, lo, hi):
    """Fallback: an empty 8 x 6 x 3 m box room seen from a circling camera."""
    u, v = np.meshgrid(np.arange(WIDTH, dtype=np.float64), np.arange(HEIGHT, dtype=np.float64))
    fx, fy, cx, cy = INTRINSICS
    d_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    centre = 0.5 * (lo + hi)
    with open(depth_path, "wb") as fh:
        for i in range(n_frames):
            a = 2 * np.pi * i / n_frames
            eye = centre + np.array([1.5 * np.cos(a), 1.2 * np.sin(a), 0.0])
            fwd = np.array([np.cos(a + 2.0), np.sin(a + 2.0), -0.2])
            fwd /= np.linalg.norm(fwd)
            right = np.cross(fwd, [0, 0, 1.0])
            right /= np.linalg.norm(right)
            T = np.eye(4)
            T[:3, :3] = np.stack([right, np.cross(fwd, right), fwd], axis=1)
            T[:3, 3] = eye
            d = d_cam @ T[:3, :3].T
            with np.errstate(divide="ignore"):
                t = np.min(np.maximum((hi - eye) / d, (lo - eye) / d), axis=-1)
            t[t > 6.0] = 0.0  # out of sensor range
            t.astype(np.float32).tofile(fh)
            poses[i] = T


def read_frame(fh, i: int, buf: np.ndarray) -> np.ndarray:
    fh.seek(i * buf.nbytes)
    fh.readinto(memoryview(buf).cast("B"))
    return buf


# ------------------------------------------------------------------ workers (own process)

def rss_mb() -> float:
    """Current resident set size (MB) from /proc, or the peak where unavailable."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except OSError:
        return peak_rss_mb()


def peak_rss_mb() -> float:
    """Peak resident set size (MB) of this process image.

    /proc's VmHWM starts afresh at exec; getrusage's ru_maxrss would carry the parent's
    peak (the renderer) over into the worker.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def worker_map(args) -> dict:
    """Map the frames at one voxel size; timings, memory and volumes."""
    from pdcmap.mapping import MapConfig, OccupancyMap

    poses = np.load(args.poses)
    n = min(args.frames, poses.shape[0])
    lo, hi = np.asarray(json.loads(args.bounds), dtype=np.float64)
    cfg = MapConfig(voxel_size=args.voxel, map_size=15.0)
    # Centre the (fixed-size, 15 m) cube on the room.
    origin = 0.5 * (lo + hi) - 0.5 * cfg.cube_size
    cfg = cfg.with_(origin=tuple(origin))
    m = OccupancyMap(cfg)
    buf = np.empty((HEIGHT, WIDTH), np.float32)
    checkpoints = sorted({int(c) for c in args.checkpoints.split(",") if c}) if args.checkpoints else []
    with open(args.depth, "rb") as fh:
        # Warm-up outside the statistics: loads the compiled kernels from numba's cache.
        warm = OccupancyMap(cfg.with_(map_size=2.0, origin=None))
        warm.integrate(np.full((HEIGHT, WIDTH), 0.5, np.float32), np.eye(4), INTRINSICS)
        del warm
        rss_start = rss_mb()
        m.timings = {}
        wall, cpu, marks = [], [], []
        for i in range(n):
            depth = read_frame(fh, i, buf)
            t0, c0 = time.perf_counter(), time.process_time()
            m.integrate(depth, poses[i], INTRINSICS)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            if i + 1 in checkpoints:
                marks.append({"frames": i + 1, "rss_mb": round(rss_mb(), 1),
                              "peak_rss_mb": round(peak_rss_mb(), 1),
                              "map_mb": round(m.memory_bytes(live=True) / 2 ** 20, 1),
                              "blocks": m.n_blocks, "nodes": m.n_nodes,
                              "observed_m3": round(m.observed_volume(), 3)})
    wall_ms, cpu_ms = 1000 * np.asarray(wall), 1000 * np.asarray(cpu)
    return {
        "voxel_size": args.voxel,
        "frames": n,
        "cube_voxels": m.size_voxels,
        "median_ms": round(float(np.median(wall_ms)), 1),
        "p90_ms": round(float(np.percentile(wall_ms, 90)), 1),
        "mean_ms": round(float(np.mean(wall_ms)), 1),
        "cpu_median_ms": round(float(np.median(cpu_ms)), 1),
        "stages_ms": {k: {"wall": round(1000 * v[0] / n, 1), "cpu": round(1000 * v[1] / n, 1)}
                      for k, v in m.timings.items()},
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "rss_before_mapping_mb": round(rss_start, 1),
        "map_mb": round(m.memory_bytes(live=True) / 2 ** 20, 1),
        "map_capacity_mb": round(m.memory_bytes() / 2 ** 20, 1),
        "blocks": m.n_blocks,
        "nodes": m.n_nodes,
        "free_m3_p0.0004": round(m.free_volume(0.0004), 3),
        "free_m3_p0.03": round(m.free_volume(0.03), 3),
        "occupied_m3": round(m.occupied_volume(), 3),
        "checkpoints": marks,
    }


def worker_teddy(args) -> dict:
    """Map TUM fr3/teddy (raw depth, TUM preset) at one voxel size; as :func:`worker_map`."""
    from pdcmap.data import open_sequence
    from pdcmap.evaluation.fusion import fuse_raw
    from pdcmap.evaluation.map_setup import build_map_config
    from pdcmap.mapping import OccupancyMap

    seq = open_sequence(args.depth)
    n = min(args.frames, len(seq)) if args.frames else len(seq)
    cfg = build_map_config(seq, preset="tum", voxel_size=args.voxel)
    intr = seq.intrinsics
    frames = []
    for i in range(n):  # decoded before timing: integrate() alone is measured
        f = seq[i]
        frames.append((fuse_raw(f.depth).depth, np.asarray(f.T_WC, np.float64)))
    warm = OccupancyMap(cfg.with_(map_size=2.0, origin=None))
    warm.integrate(frames[0][0], np.eye(4), intr)
    del warm
    rss_start = rss_mb()
    m = OccupancyMap(cfg)
    m.timings = {}
    wall, cpu = [], []
    for depth, T in frames:
        t0, c0 = time.perf_counter(), time.process_time()
        m.integrate(depth, T, intr)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    wall_ms, cpu_ms = 1000 * np.asarray(wall), 1000 * np.asarray(cpu)
    saved = {}
    if args.save_maps:  # for byte-for-byte comparisons of the maps across versions
        path = m.save(Path(args.save_maps) / f"teddy_{args.voxel}.pdcmap")
        saved = {"map_file": str(path), "map_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    return {
        "voxel_size": args.voxel, "frames": n, "cube_voxels": m.size_voxels, **saved,
        "threads": int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count() or 1)),
        "median_ms": round(float(np.median(wall_ms)), 1), "p90_ms": round(float(np.percentile(wall_ms, 90)), 1),
        "mean_ms": round(float(np.mean(wall_ms)), 1), "cpu_median_ms": round(float(np.median(cpu_ms)), 1),
        "stages_ms": {k: {"wall": round(1000 * v[0] / n, 1), "cpu": round(1000 * v[1] / n, 1)}
                      for k, v in m.timings.items()},
        "peak_rss_mb": round(peak_rss_mb(), 1), "rss_before_mapping_mb": round(rss_start, 1),
        "map_mb": round(m.memory_bytes(live=True) / 2 ** 20, 1), "blocks": m.n_blocks, "nodes": m.n_nodes,
        "free_m3_p0.0004": round(m.free_volume(0.0004), 3), "free_m3_p0.03": round(m.free_volume(0.03), 3),
        "occupied_m3": round(m.occupied_volume(), 3),
    }


def worker_octomap(args) -> dict:
    """Insert the frames' point clouds into pyoctomap; ms per frame."""
    import pyoctomap

    poses = np.load(args.poses)
    n = min(args.frames, poses.shape[0])
    fx, fy, cx, cy = INTRINSICS
    u, v = np.meshgrid(np.arange(WIDTH, dtype=np.float64), np.arange(HEIGHT, dtype=np.float64))
    tree = pyoctomap.OcTree(args.voxel)
    buf = np.empty((HEIGHT, WIDTH), np.float32)
    times, points = [], []
    with open(args.depth, "rb") as fh:
        for i in range(n):
            depth = read_frame(fh, i, buf).astype(np.float64)
            ok = np.isfinite(depth) & (depth > 0)
            z = depth[ok]
            pc = np.stack([(u[ok] - cx) / fx * z, (v[ok] - cy) / fy * z, z], axis=1)
            T = poses[i]
            pw = np.ascontiguousarray(pc @ T[:3, :3].T + T[:3, 3])
            t0 = time.perf_counter()
            tree.insertPointCloud(pw, np.ascontiguousarray(T[:3, 3]), -1.0)
            times.append(time.perf_counter() - t0)
            points.append(len(pw))
    ms = 1000 * np.asarray(times)
    return {"voxel_size": args.voxel, "frames": n, "median_ms": round(float(np.median(ms)), 1),
            "mean_points": int(np.mean(points)), "leaves": int(tree.getNumLeafNodes()),
            "peak_rss_mb": round(peak_rss_mb(), 1)}


def run_worker(kind: str, seq: dict, voxel: float, frames: int, checkpoints: str = "",
               timeout: float = 3600, threads: int | None = None, save_maps: str | None = None) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", kind, "--depth", seq["depth"],
           "--poses", seq["poses"], "--bounds", json.dumps(seq["bounds"]), "--voxel", str(voxel),
           "--frames", str(frames), "--checkpoints", checkpoints]
    if save_maps:
        cmd += ["--save-maps", save_maps]
    env = dict(os.environ)
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    if out.returncode != 0:
        raise RuntimeError(f"{kind} worker failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ report

def load() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def print_host(result: dict) -> None:
    """The host and its speed probes (benchmarks/_host.py) before and after the runs."""
    m = result["machine"]
    print(f"Host: {m.get('cpu', '?')}, {m['cpus']} cpus, {m.get('mhz', '?')} MHz, {' '.join(m.get('flags', []))}; "
          f"load {result['load_start']} -> {result['load_end']}; "
          + probe_text(result["probe_start_ms"], result["probe_end_ms"]))


def print_teddy(rows: list[dict]) -> None:
    print("\nCamera rate: TUM fr3/teddy, 640x480, raw depth, TUM preset")
    print(f"{'voxel m':>8} {'cube':>6} {'frames':>6} {'threads':>7} {'median ms':>9} {'p90 ms':>7} {'cpu ms':>7} "
          f"{'target':>7} {'blocks':>7} {'free m3 (.0004/.03)':>20} {'occ m3':>7}")
    for r in rows:
        target = TEDDY_TARGETS_MS.get(r["voxel_size"])
        print(f"{r['voxel_size']:>8} {r['cube_voxels']:>6} {r['frames']:>6} {r['threads']:>7} {r['median_ms']:>9} "
              f"{r['p90_ms']:>7} {r['cpu_median_ms']:>7} {('<= %g' % target) if target else '':>7} {r['blocks']:>7} "
              f"{r['free_m3_p0.0004']:>9}/{r['free_m3_p0.03']:<10} {r['occupied_m3']:>7}")
    for r in rows:
        stages = ", ".join(f"{k} {v['wall']}" for k, v in r["stages_ms"].items())
        print(f"  {r['voxel_size']} m stages (wall ms/frame): {stages}")


def print_table(result: dict) -> None:
    if not result["resolutions"]:
        return
    print("\nOccupancy mapping, 640x480 frames of", result["sequence"]["source"],
          f"({result['sequence']['scene']}, seed {result['sequence']['seed']})")
    print(f"{'voxel m':>8} {'cube':>6} {'frames':>6} {'median ms':>9} {'p90 ms':>7} {'cpu ms':>7} "
          f"{'target':>7} {'peak RSS MB':>11} {'map MB':>7} {'free m3 (.0004/.03)':>20} {'occ m3':>7}")
    for r in result["resolutions"]:
        target = TARGETS_MS.get(r["voxel_size"])
        print(f"{r['voxel_size']:>8} {r['cube_voxels']:>6} {r['frames']:>6} {r['median_ms']:>9} {r['p90_ms']:>7} "
              f"{r['cpu_median_ms']:>7} {('<= %g' % target) if target else '':>7} {r['peak_rss_mb']:>11} "
              f"{r['map_mb']:>7} {r['free_m3_p0.0004']:>9}/{r['free_m3_p0.03']:<10} {r['occupied_m3']:>7}")
    for r in result["resolutions"]:
        stages = ", ".join(f"{k} {v['wall']}" for k, v in r["stages_ms"].items())
        print(f"  {r['voxel_size']} m stages (wall ms/frame): {stages}")
    g = result.get("growth")
    if g:
        print(f"\nMemory growth at {g['voxel_size']} m (RSS / peak RSS / live map MB, blocks, observed m3):")
        for c in g["checkpoints"]:
            print(f"  after {c['frames']:>4} frames: {c['rss_mb']:>7} / {c['peak_rss_mb']:>7} / {c['map_mb']:>6} MB, "
                  f"{c['blocks']} blocks, {c['observed_m3']} m3")
    o = result.get("octomap")
    if o:
        print(f"\nOctoMap {o['voxel_size']} m: {o['median_ms']} ms/frame over {o['frames']} frames "
              f"({o['mean_points']} points each); pdcmap {o['pdcmap_median_ms']} ms -> {o['speedup']}x faster")
    print(f"load average (1, 5, 15 min) at start {result['load_start']}, at end {result['load_end']}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=200)
    p.add_argument("--resolutions", default="0.0146,0.02,0.01", help="comma-separated voxel sizes (m)")
    p.add_argument("--octomap-frames", type=int, default=20, help="0 skips OctoMap")
    p.add_argument("--octomap-resolution", type=float, default=0.02)
    p.add_argument("--growth-frames", type=int, default=None,
                   help="frames of the memory-growth run at 0.0146 m (default 2 x --frames; 0 skips)")
    p.add_argument("--teddy-resolutions", default="0.02,0.0146",
                   help="voxel sizes (m) of the TUM fr3/teddy case ('' skips it)")
    p.add_argument("--teddy-threads", type=int, default=2, help="numba threads of the teddy case")
    p.add_argument("--save-maps", default=None,
                   help="folder: save the teddy maps there (teddy_<voxel>.pdcmap) and report their SHA-256, "
                        "to compare maps byte for byte across versions")
    p.add_argument("--scene", default="office")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="write all figures here")
    # internal: worker mode
    p.add_argument("--worker", choices=["map", "octomap", "teddy"], help=argparse.SUPPRESS)
    p.add_argument("--depth", help=argparse.SUPPRESS)
    p.add_argument("--poses", help=argparse.SUPPRESS)
    p.add_argument("--bounds", help=argparse.SUPPRESS)
    p.add_argument("--voxel", type=float, help=argparse.SUPPRESS)
    p.add_argument("--checkpoints", default="", help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    if args.worker:
        out = {"map": worker_map, "octomap": worker_octomap, "teddy": worker_teddy}[args.worker](args)
        print(json.dumps(out))
        return 0

    resolutions = [float(r) for r in args.resolutions.split(",") if r] if args.frames else []
    growth = 2 * args.frames if args.growth_frames is None else args.growth_frames
    n_render = max([args.frames, growth, args.octomap_frames])
    result = {"machine": host_info(), "probe_start_ms": speed_probe_ms(),
              "load_start": load(), "intrinsics": INTRINSICS, "size": [WIDTH, HEIGHT], "resolutions": []}
    teddy = [float(r) for r in args.teddy_resolutions.split(",") if r]
    if teddy and TEDDY.is_dir():
        result["teddy"] = []
        for voxel in teddy:
            print(f"[bench_mapping] TUM fr3/teddy at {voxel} m, {args.teddy_threads} threads ...", flush=True)
            r = run_worker("teddy", {"depth": str(TEDDY), "poses": "", "bounds": [[0, 0, 0], [1, 1, 1]]}, voxel, 0,
                           threads=args.teddy_threads, save_maps=args.save_maps)
            result["teddy"].append(r)
            print(f"  median {r['median_ms']} ms (target {TEDDY_TARGETS_MS.get(voxel, '-')}), "
                  f"cpu {r['cpu_median_ms']} ms", flush=True)
            if "map_sha256" in r:
                print(f"  map {r['map_file']} sha256 {r['map_sha256']}", flush=True)
    elif teddy:
        print(f"[bench_mapping] TUM fr3/teddy not found at {TEDDY}: skipped", flush=True)
    if n_render == 0:
        result["load_end"] = load()
        result["probe_end_ms"] = speed_probe_ms()
        print_host(result)
        if result.get("teddy"):
            print_teddy(result["teddy"])
        _write_json(args.json, result)
        return 0
    with tempfile.TemporaryDirectory(prefix="pdcmap-bench-") as tmp:
        print(f"[bench_mapping] rendering {n_render} frames of {args.scene} (seed {args.seed}) ...", flush=True)
        seq = make_sequence(n_render, args.scene, args.seed, Path(tmp))
        result["sequence"] = {k: v for k, v in seq.items() if k not in ("depth", "poses")}
        result["resolutions"] = []
        for voxel in resolutions:
            print(f"[bench_mapping] mapping {args.frames} frames at {voxel} m ...", flush=True)
            r = run_worker("map", seq, voxel, args.frames)
            result["resolutions"].append(r)
            print(f"  median {r['median_ms']} ms, p90 {r['p90_ms']} ms, peak RSS {r['peak_rss_mb']} MB", flush=True)
        if growth:
            print(f"[bench_mapping] memory growth: {growth} frames at 0.0146 m ...", flush=True)
            g = run_worker("map", seq, 0.0146, growth, checkpoints=f"{growth // 2},{growth}")
            result["growth"] = {"voxel_size": 0.0146, "checkpoints": g["checkpoints"],
                                "median_ms": g["median_ms"], "peak_rss_mb": g["peak_rss_mb"]}
        if args.octomap_frames:
            print(f"[bench_mapping] OctoMap: {args.octomap_frames} frames at {args.octomap_resolution} m ...",
                  flush=True)
            try:
                o = run_worker("octomap", seq, args.octomap_resolution, args.octomap_frames)
            except RuntimeError as exc:
                print(f"  OctoMap skipped: {exc}")
                o = None
            if o is not None:
                ours = next((r for r in result["resolutions"] if abs(r["voxel_size"] - args.octomap_resolution) < 1e-9),
                            None)
                if ours is None:
                    ours = run_worker("map", seq, args.octomap_resolution, args.octomap_frames)
                o["pdcmap_median_ms"] = ours["median_ms"]
                o["speedup"] = round(o["median_ms"] / max(ours["median_ms"], 1e-9), 1)
                result["octomap"] = o
    result["load_end"] = load()
    result["probe_end_ms"] = speed_probe_ms()
    print_host(result)
    print_table(result)
    if result.get("teddy"):
        print_teddy(result["teddy"])
    _write_json(args.json, result)
    return 0


def _write_json(path: str | None, result: dict) -> None:
    if path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2))
        print(f"[bench_mapping] wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
