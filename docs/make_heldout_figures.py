"""The held-out scene style's picture and hole statistics (README section "A held-out scene style").

``panel``: one row per held-out family (RGB, ground-truth depth, raw depth with the
sensor model's holes, normals) -> ``docs/heldout_panel.png``.

``holes``: the share of pixels missing from the raw depth, by cause (``hole_cause``
channel), per family of both styles, over ``--seeds`` x ``--frames-per-seed`` frames
(every ``--stride``-th frame of each sequence), plus the frame rate of rendering + sensor
model per style. The families are visited round robin, so that a busy machine slows both
styles alike. Usage::

    python docs/make_heldout_figures.py panel --out docs/heldout_panel.png
    python docs/make_heldout_figures.py holes --size 320x240 --json out/heldout_holes.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.data.frame import HOLE_CAUSES  # noqa: E402
from pdcmap.data.heldout import HELDOUT_FAMILIES  # noqa: E402
from pdcmap.data.scenes import SCENE_FAMILIES  # noqa: E402
from pdcmap.data.synth import (  # noqa: E402
    _STREAM_FRAME,
    SynthConfig,
    _prepare,
    _seed_sequence,
    get_style,
    render_frame,
)
from pdcmap.data.visualize import Tile, depth_tile, draw_panel, normals_rgb  # noqa: E402


def _size(text: str) -> tuple[int, int]:
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def panel(args) -> None:
    cfg = SynthConfig(width=args.size[0], height=args.size[1])
    tiles = []
    for family in HELDOUT_FAMILIES:
        style = get_style("heldout")
        scene, traj = _prepare(family, args.seed, args.frame + 1, cfg, style)
        renderer = style.make_renderer(scene, cfg)
        rng = np.random.default_rng(_seed_sequence(family, args.seed, _STREAM_FRAME, args.frame, style=style))
        f = render_frame(renderer, traj.poses[args.frame], cfg.intrinsics, rng, cfg.degradation)
        label = f"{family} (seed {args.seed}, {traj.mode})"
        tiles += [Tile(f"{label}: RGB", f.rgb),
                  depth_tile("ground-truth depth [m]", f.depth_gt, 0.0, args.max_depth, show_missing=False),
                  depth_tile("raw depth [m]", f.depth, 0.0, args.max_depth),
                  Tile("normals (camera frame)", normals_rgb(f.normals_gt))]
        print(f"{label}: {100 * (f.depth == 0).mean():.0f} % of raw depth missing", flush=True)
    draw_panel(tiles, args.out, title=f"held-out style, frame {args.frame} of each family", ncols=4,
               tile_width_in=2.9, dpi=args.dpi)
    print(f"wrote {args.out}")


def holes(args) -> None:
    cfg = SynthConfig(width=args.size[0], height=args.size[1])
    jobs = [("training", f) for f in SCENE_FAMILIES] + [("heldout", f) for f in HELDOUT_FAMILIES]
    n_frames = args.stride * (args.frames_per_seed - 1) + 1
    counts = {j: np.zeros(max(HOLE_CAUSES) + 1, np.int64) for j in jobs}
    pixels = {j: 0 for j in jobs}
    times = {"training": [], "heldout": []}
    for seed in range(args.seed, args.seed + args.seeds):
        runners = {}
        for style, family in jobs:
            st = get_style(style)
            scene, traj = _prepare(family, seed, n_frames, cfg, st)
            runners[(style, family)] = (st, st.make_renderer(scene, cfg), traj)
        for k in range(0, n_frames, args.stride):
            for job in jobs:
                st, renderer, traj = runners[job]
                rng = np.random.default_rng(_seed_sequence(job[1], seed, _STREAM_FRAME, k, style=st))
                t = time.perf_counter()
                f = render_frame(renderer, traj.poses[k], cfg.intrinsics, rng, cfg.degradation)
                if k:  # the first frame of a sequence also builds its shadow maps
                    times[job[0]].append(time.perf_counter() - t)
                counts[job] += np.bincount(f.hole_cause.ravel(), minlength=len(counts[job]))
                pixels[job] += f.hole_cause.size
        print(f"seed {seed} done", flush=True)
    names = [HOLE_CAUSES[c] for c in sorted(HOLE_CAUSES)]
    rows = []
    for style, family in jobs:
        share = {HOLE_CAUSES[c]: float(counts[(style, family)][c] / pixels[(style, family)]) for c in HOLE_CAUSES}
        share["all"] = float(sum(share.values()))
        rows.append({"style": style, "family": family, "frames": pixels[(style, family)] // (cfg.width * cfg.height),
                     **share})
    for style in ("training", "heldout"):
        sub = [r for r in rows if r["style"] == style]
        rows.append({"style": style, "family": "(mean)", "frames": sum(r["frames"] for r in sub),
                     **{k: float(np.mean([r[k] for r in sub])) for k in names + ["all"]}})
    fps = {s: 1.0 / statistics.median(v) for s, v in times.items() if v}
    head = "| style | family | " + " | ".join(names) + " | all holes |"
    print(head)
    print("|" + "---|" * (len(names) + 3))
    for r in rows:
        print(f"| {r['style']} | {r['family']} | " + " | ".join(f"{100 * r[k]:.1f} %" for k in names)
              + f" | {100 * r['all']:.1f} % |")
    print("frames/s (render + sensor model, median over frames): "
          + ", ".join(f"{s} {v:.2f}" for s, v in fps.items()))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"size": f"{cfg.width}x{cfg.height}", "rows": rows,
                                               "frames_per_s": fps}, indent=2))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("panel", help="one frame of each held-out family")
    p.add_argument("--out", default=str(ROOT / "docs" / "heldout_panel.png"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frame", type=int, default=120)
    p.add_argument("--size", type=_size, default=(320, 240))
    p.add_argument("--max-depth", type=float, default=12.0)
    p.add_argument("--dpi", type=int, default=90)
    p.set_defaults(func=panel)
    h = sub.add_parser("holes", help="hole shares by cause per family, both styles")
    h.add_argument("--size", type=_size, default=(320, 240))
    h.add_argument("--seed", type=int, default=0, help="first seed")
    h.add_argument("--seeds", type=int, default=3)
    h.add_argument("--frames-per-seed", type=int, default=20)
    h.add_argument("--stride", type=int, default=15, help="frames between the measured ones (30 Hz)")
    h.add_argument("--json", default=None)
    h.set_defaults(func=holes)
    args = parser.parse_args(argv)
    args.func(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
