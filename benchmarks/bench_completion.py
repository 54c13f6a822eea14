"""Speed of depth completion: training throughput and pipeline inference.

- Training throughput (images/s) of the default model at 320x256 (batch 4): one
  optimiser step of the auxiliary networks, and one of the completion network (with the
  auxiliary networks' forward pass, the loss and Adam), fp32 against bf16 autocast with
  channels-last.
- Inference ms per 320x240 frame of the whole pipeline (normals -> boundaries ->
  completion, including resizing / padding) for the default model and the paper's
  (c = 64, two decoders): fp32, fp32 channels-last, bf16 autocast + channels-last, ONNX
  Runtime (and torch.compile with ``--compile``).

Timings are medians; the variants of one measurement run interleaved (round robin) so
that a busy machine slows them alike. Weights are random (speed does not depend on
them). Usage::

    python benchmarks/bench_completion.py --json out/bench/completion.json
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

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch: see pdcmap/completion/__init__.py

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pdcmap.completion.config import TrainConfig, load_train_config  # noqa: E402
from pdcmap.completion.inputs import aux_input, boundary_probabilities, completion_input  # noqa: E402
from pdcmap.completion.loss import CompletionLoss, boundary_loss, normals_loss  # noqa: E402
from pdcmap.completion.networks import build_networks  # noqa: E402
from pdcmap.completion.pipeline import CompletionPipeline  # noqa: E402
from pdcmap.completion.train import cpu_supports_bf16  # noqa: E402

CONFIGS = {"default": ROOT / "pdcmap" / "configs" / "default.yaml",
           "paper": ROOT / "pdcmap" / "configs" / "paper.yaml"}
SHIPPED = ROOT / "pdcmap" / "models" / "default.pt"  # "shipped": the architecture of the shipped model


def load_config(name: str) -> TrainConfig:
    """The training configuration ``name``; for ``shipped``, one holding the shipped model's
    architecture (read from its checkpoint)."""
    if name == "shipped":
        from pdcmap.completion.checkpoint import load_checkpoint

        return TrainConfig(model=load_checkpoint(SHIPPED)["model_config_obj"])
    return load_train_config(CONFIGS[name])


def interleaved(fns: dict, repeats: int, budget_s: float) -> dict[str, dict]:
    """Median seconds of each callable, run round robin after one warm-up call each.

    A variant stops repeating once it has spent ``budget_s`` (after at least 2 runs).
    """
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            if len(times[name]) >= 2 and sum(times[name]) > budget_s:
                continue
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    return {k: {"median_s": statistics.median(v), "min_s": min(v), "runs": len(v)} for k, v in times.items()}


def training_steps(cfg: TrainConfig, batch: int, height: int, width: int, bf16: bool) -> dict:
    """Closures running one aux and one completion optimiser step."""
    torch.manual_seed(0)
    nets = build_networks(cfg.model)
    loss_fn = CompletionLoss(cfg.loss, nets["bc"], cfg.model.depth_norm_m)
    mf = torch.channels_last if bf16 else torch.contiguous_format
    for n in nets.values():
        n.to(memory_format=mf).train()
    g = torch.Generator().manual_seed(0)
    rgb = torch.rand(batch, 3, height, width, generator=g).contiguous(memory_format=mf)
    gt = 1 + 4 * torch.rand(batch, 1, height, width, generator=g)
    depth = (gt * (torch.rand(batch, 1, height, width, generator=g) > 0.3)).contiguous(memory_format=mf)
    normals_gt = torch.nn.functional.normalize(torch.randn(batch, 3, height, width, generator=g), dim=1)
    labels = torch.randint(0, 3, (batch, height, width), generator=g)
    aux_params = list(nets["normals"].parameters()) + list(nets["boundaries"].parameters())
    comp_params = list(nets["completion"].parameters()) + list(nets["bc"].parameters())
    aux_opt = torch.optim.Adam(aux_params, lr=1e-4, weight_decay=1e-3)
    comp_opt = torch.optim.Adam(comp_params, lr=1e-4, weight_decay=1e-3)
    weights = torch.tensor(cfg.loss.boundary_class_weights)
    dn = cfg.model.depth_norm_m

    def autocast():
        return torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16)

    def aux_step():
        aux_opt.zero_grad()
        with autocast():
            loss = normals_loss(nets["normals"](aux_input(rgb, depth, dn)).float(), normals_gt) + \
                boundary_loss(nets["boundaries"](rgb), labels, weights)
        loss.backward()
        aux_opt.step()

    def completion_step():
        comp_opt.zero_grad()
        with autocast():
            with torch.no_grad():
                n = nets["normals"](aux_input(rgb, depth, dn)).float()
                b = boundary_probabilities(nets["boundaries"](rgb))
            x = completion_input(rgb, depth, n, b, dn)
            d, s = nets["completion"](x)
            loss, _ = loss_fn(d, s, gt)
        loss.backward()
        comp_opt.step()

    return {"aux": aux_step, "completion": completion_step}


def bench_training(cfg: TrainConfig, batch: int, repeats: int, budget: float) -> dict:
    h, w = 256, 320
    fp32 = training_steps(cfg, batch, h, w, bf16=False)
    bf16 = training_steps(cfg, batch, h, w, bf16=True)
    fns = {f"{stage}_{kind}": steps[stage] for kind, steps in (("fp32", fp32), ("bf16_cl", bf16))
           for stage in ("aux", "completion")}
    res = interleaved(fns, repeats, budget)
    out = {}
    for name, r in res.items():
        out[name] = {**r, "images_per_s": batch / r["median_s"]}
    return {"size_hw": [h, w], "batch": batch, "width": cfg.model.width, "steps": out}


def pipeline_variants(cfg: TrainConfig, compile_: bool) -> dict:
    torch.manual_seed(0)
    nets = build_networks(cfg.model)
    base = dict(normals=nets["normals"], boundaries=nets["boundaries"], completion=nets["completion"])
    variants = {
        "fp32": CompletionPipeline.from_networks(**base, channels_last=False),
        "fp32_channels_last": CompletionPipeline.from_networks(**base, channels_last=True),
        "bf16_channels_last": CompletionPipeline.from_networks(**base, channels_last=True, bf16=True),
    }
    try:
        from pdcmap.completion.export import OnnxRuntimeModule

        ort_pipe = CompletionPipeline.from_networks(**base, channels_last=False)
        ort_pipe.module = OnnxRuntimeModule(ort_pipe.module)
        variants["onnxruntime"] = ort_pipe
    except ImportError:
        pass
    if compile_:
        comp = CompletionPipeline.from_networks(**base, channels_last=False)
        comp.module = torch.compile(comp.module)
        variants["torch_compile"] = comp
    return variants


def bench_inference(name: str, cfg: TrainConfig, repeats: int, budget: float, compile_: bool) -> dict:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    depth = rng.uniform(0.8, 6.0, (240, 320)).astype(np.float32)
    depth[rng.random((240, 320)) < 0.3] = 0
    variants = pipeline_variants(cfg, compile_)
    t0 = time.perf_counter()
    res = interleaved({k: (lambda p=p: p.complete(rgb, depth)) for k, p in variants.items()}, repeats, budget)
    out = {k: {**v, "ms_per_frame": 1000 * v["median_s"]} for k, v in res.items()}
    fastest = min(out, key=lambda k: out[k]["median_s"])
    params = sum(p.numel() for n in ("normals", "boundaries", "completion")
                 for p in getattr(variants["fp32"].module, n).parameters())
    return {"model": name, "width": cfg.model.width, "variant": cfg.model.variant, "parameters": params,
            "frame_hw": [240, 320], "paths": out, "fastest": fastest,
            "fastest_ms": out[fastest]["ms_per_frame"], "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", default=None, metavar="FILE", help="write the results here")
    ap.add_argument("--repeats", type=int, default=9, help="timed runs per variant (default 9)")
    ap.add_argument("--budget", type=float, default=40.0, metavar="S",
                    help="seconds a variant may spend before it stops repeating (default 40)")
    ap.add_argument("--models", default="shipped,default,paper",
                    help="comma-separated: shipped (the architecture of pdcmap/models/default.pt), "
                         "default (pdcmap/configs/default.yaml), paper (default: all three)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = default)")
    ap.add_argument("--batch", type=int, default=4, help="training batch (default 4)")
    ap.add_argument("--skip-training", action="store_true")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile (slow to compile)")
    args = ap.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    result = {
        "environment": {
            "python": platform.python_version(), "torch": str(torch.__version__),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "cpu_native_bf16": cpu_supports_bf16(),
            "threads": torch.get_num_threads(), "machine": platform.machine(),
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "load_average": list(os.getloadavg()),
        },
    }
    print(f"torch {torch.__version__}, {result['environment']['cpu_capability']}, native bf16: "
          f"{result['environment']['cpu_native_bf16']}, {torch.get_num_threads()} threads")
    names = [n for n in args.models.split(",") if n != "shipped" or SHIPPED.is_file()]
    cfgs = {name: load_config(name) for name in names}
    if not args.skip_training and "default" in cfgs:
        tr = bench_training(cfgs["default"], args.batch, args.repeats, args.budget)
        result["training"] = tr
        print(f"\ntraining throughput, default model (c={tr['width']}), {tr['batch']}x320x256:")
        for name, r in tr["steps"].items():
            print(f"  {name:18s} {r['images_per_s']:7.2f} images/s  ({1000 * r['median_s']:.0f} ms/step, {r['runs']} runs)")
    result["inference"] = {}
    for name, cfg in cfgs.items():
        r = bench_inference(name, cfg, args.repeats, args.budget, args.compile)
        result["inference"][name] = r
        print(f"\npipeline, {name} model (c={r['width']}, {r['parameters'] / 1e6:.2f} M parameters), 320x240 frame:")
        for path, v in r["paths"].items():
            print(f"  {path:20s} {v['ms_per_frame']:9.1f} ms/frame  ({v['runs']} runs)")
        print(f"  fastest: {r['fastest']} ({r['fastest_ms']:.1f} ms)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
