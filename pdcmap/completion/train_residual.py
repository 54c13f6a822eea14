"""Training of the residual completion network (``pdcmap train-residual``).

Two stages, both resumable:

1. **Samples.** For ``frames_per_sequence`` frames spread over each training and
   validation sequence, one *hide variant* per frame (cycling through
   :attr:`ResidualTrainConfig.variants`):

   - ``own``: the frame's own raw depth;
   - ``range``: measured depth beyond a cut drawn between the 30th and 80th percentile
     of the frame's measured depth is hidden too (:func:`pdcmap.data.hide.range_cut_mask`),
     so that far holes are not bound to one sensor's range;
   - ``transplant``: the holes of another frame of the sequence are laid on its
     measured pixels (:func:`pdcmap.data.hide.transplant_mask`), the shapes of real
     holes on surfaces of every depth.

   The geometry method runs on the depth that is left, and the sample (RGB, input
   depth, ground truth, the geometry's depth, sigma and rules) is cached as one ``.npz``
   per sample in ``out_dir/samples`` (written atomically; existing ones are reused).
2. **Training.** Random crops (and horizontal flips) of the cached samples; the loss is
   the negative log-likelihood of the log-depth error on hole pixels with ground truth,
   Laplace (``|e| / b + log b``) or Gaussian (``e^2 / 2b^2 + log b``), per hole cause
   plus the cause's cross-entropy for a model with causes (:func:`residual_loss`); Adam
   with cosine decay. ``out_dir/last.pt`` holds the full training state every ``save_every`` steps
   and on Ctrl-C; ``out_dir/model.pt`` the final model
   (:func:`~pdcmap.completion.residual.save_residual_model`) with the validation
   metrics in its metadata.

Batches depend only on the seed and the step, so a resumed run draws the same batches.
"""

from __future__ import annotations

import io
import json
import math
import os
import signal
import time
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from pdcmap.completion.checkpoint import read_torch_file, save_checkpoint
from pdcmap.completion.dataset import find_sequences
from pdcmap.completion.geometric import GeometryCompletion, GeometryConfig
from pdcmap.completion.residual import (
    _MIN_DEPTH,
    ResidualModelConfig,
    residual_features,
    run_residual_net,
    save_residual_model,
)
from pdcmap.completion.train import TrainingInterrupted
from pdcmap.config import from_dict, load_yaml, to_dict
from pdcmap.data.frame import HOLE_RANGE
from pdcmap.data.hide import range_cut_mask, transplant_mask
from pdcmap.data.open import open_sequence
from pdcmap.errors import CheckpointError, ConfigError, DataError
from pdcmap.io_utils import atomic_open, atomic_write_text

VARIANTS = ("own", "range", "transplant")
#: Region codes of a sample's pixels.
REGION_MEASURED, REGION_RANGE, REGION_OTHER = 0, 1, 2


@dataclass
class ResidualTrainConfig:
    """A residual-network training run (YAML-loadable, :func:`load_residual_train_config`).

    Attributes
    ----------
    train, val : list of str
        Sequence folders, or folders of them, with ground-truth depth.
    out_dir : str
        Where samples, checkpoints and the model go.
    frames_per_sequence : int
        Frames spread over each sequence (one sample each).
    variants : list of str
        Hide variants, cycled over the frames (:data:`VARIANTS`).
    steps, batch_size : int
    crop : (int, int)
        Training crop ``(height, width)`` in pixels of the model resolution.
    lr : float
        Adam's initial learning rate (cosine decay to 0 over ``steps``).
    seed : int
    workers : int
        Processes that prepare samples.
    threads : int
        Torch threads for training (0 = torch's default).
    save_every : int
        Steps between saves of ``last.pt``.
    progress : bool
    model : ResidualModelConfig
    geometry : GeometryConfig
        The geometry method whose completions the network corrects (default: its
        defaults). It is stored with the model, so that the method runs the same
        geometry (``prior_weight: 0`` trains the ablation without plane priors).
    """

    train: list[str] = field(default_factory=lambda: ["data/synth/train"])
    val: list[str] = field(default_factory=lambda: ["data/synth/val"])
    out_dir: str = "runs/residual"
    frames_per_sequence: int = 24
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    steps: int = 2000
    batch_size: int = 8
    crop: tuple[int, int] = (128, 160)
    lr: float = 1e-3
    seed: int = 0
    workers: int = 2
    threads: int = 0
    save_every: int = 100
    progress: bool = True
    model: ResidualModelConfig = field(default_factory=ResidualModelConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)

    def __post_init__(self) -> None:
        for name in ("frames_per_sequence", "steps", "batch_size", "workers", "save_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)}")
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad or not self.variants:
            raise ConfigError(f"variants must be a non-empty list of {VARIANTS}, got {self.variants}")
        multiple = 2 ** self.model.levels
        if len(self.crop) != 2 or any(c < multiple or c % multiple for c in self.crop):
            raise ConfigError(f"crop must be two multiples of 2**levels = {multiple}, got {self.crop}")
        if not self.lr > 0:
            raise ConfigError(f"lr must be positive, got {self.lr}")


def load_residual_train_config(path: str | Path) -> ResidualTrainConfig:
    """Load a :class:`ResidualTrainConfig` from YAML (errors name the file)."""
    return load_yaml(ResidualTrainConfig, path)


# --------------------------------------------------------------------------- samples


def hide_variant(depth: np.ndarray, hole_cause: np.ndarray | None, variant: str, rng: np.random.Generator,
                 donor_depth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The input depth of a sample and its region codes.

    Parameters
    ----------
    depth : ndarray, (H, W)
        Raw depth (m), 0 = no measurement.
    hole_cause : ndarray, (H, W), optional
        The synthetic sensor's hole causes (without them every hole counts as "other").
    variant : str
        ``own``, ``range`` or ``transplant`` (module docstring).
    rng : numpy Generator
        Draws the range cut.
    donor_depth : ndarray, (H, W), optional
        The donor frame's raw depth (``transplant`` only).

    Returns
    -------
    depth : ndarray, (H, W) float32
        With the hidden pixels set to 0.
    region : ndarray, (H, W) uint8
        :data:`REGION_MEASURED`, :data:`REGION_RANGE` (beyond the sensor's or the cut's
        range) or :data:`REGION_OTHER`.
    """
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    holes = depth <= 0
    region = np.zeros(depth.shape, np.uint8)
    beyond = np.zeros(depth.shape, bool) if hole_cause is None else np.asarray(hole_cause) == HOLE_RANGE
    region[holes & beyond] = REGION_RANGE
    region[holes & ~beyond] = REGION_OTHER
    if variant == "range" and (~holes).any():
        lo, hi = np.percentile(depth[~holes], [30, 80])
        hidden = range_cut_mask(depth, float(rng.uniform(lo, hi)))
        region[hidden] = REGION_RANGE
    elif variant == "transplant" and donor_depth is not None:
        hidden = transplant_mask(depth, np.where(np.isfinite(donor_depth), donor_depth, 0.0))
        region[hidden] = REGION_OTHER
    else:
        return depth, region
    return np.where(hidden, 0.0, depth).astype(np.float32), region


def _sample_job(args: tuple) -> str:
    """Prepare one sample (in a worker process); returns its path."""
    seq_path, index, variant, out, seed, geometry = args
    out = Path(out)
    if out.exists():
        return str(out)
    seq = open_sequence(seq_path)
    frame = seq[index]
    if frame.depth_gt is None:
        raise DataError(seq_path, f"frame {index} has no ground-truth depth (depth_gt); training needs it")
    rng = np.random.default_rng([int(seed), int(index), zlib.crc32(variant.encode())])
    donor = None
    if variant == "transplant" and len(seq) > 1:
        j = int(rng.integers(0, len(seq)))
        if abs(j - index) < min(5, len(seq) // 2):
            j = (index + len(seq) // 2) % len(seq)
        donor = np.asarray(seq[j].depth, np.float32)
    depth, region = hide_variant(np.asarray(frame.depth, np.float32), frame.hole_cause, variant, rng, donor)
    result = GeometryCompletion(from_dict(GeometryConfig, geometry)).complete_detailed(
        frame.rgb, depth, frame.intrinsics, frame.T_WC)
    buffer = io.BytesIO()
    np.savez(buffer, rgb=frame.rgb, depth=depth, gt=np.asarray(frame.depth_gt, np.float32), geo=result.depth,
             geo_sigma=np.minimum(result.sigma, 1e4).astype(np.float32), prov=result.provenance, region=region)
    with atomic_open(out, "wb") as handle:
        handle.write(buffer.getvalue())
    return str(out)


def prepare_samples(sequences: list[Path], out_dir: str | Path, frames_per_sequence: int,
                    variants: list[str], seed: int = 0, workers: int = 1, progress: bool = True,
                    desc: str = "samples", geometry: GeometryConfig | None = None) -> list[Path]:
    """Cache one sample per chosen frame of each sequence (module docstring); resumable.

    ``geometry`` is the geometry method's configuration (default: its defaults). The
    folder records it in ``geometry.json``, and samples prepared with another one are
    refused rather than mixed in.

    Returns
    -------
    list of Path
        The sample files, in a fixed order.

    Raises
    ------
    ConfigError
        If ``out_dir`` holds samples of another geometry configuration.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    geometry_dict = _geometry_record(geometry if geometry is not None else GeometryConfig())
    _check_sample_geometry(out_dir, geometry_dict)
    jobs = []
    for si, seq_path in enumerate(sequences):
        n = len(open_sequence(seq_path))
        for k, index in enumerate(np.unique(np.linspace(0, n - 1, frames_per_sequence).round().astype(int))):
            variant = variants[(k + si) % len(variants)]
            name = f"{Path(seq_path).name}_{int(index):05d}_{variant}.npz"
            jobs.append((str(seq_path), int(index), variant, str(out_dir / name), seed + si, geometry_dict))
    todo = [j for j in jobs if not Path(j[3]).exists()]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc=desc, unit="sample", disable=not progress)
    if todo:
        if workers > 1:
            env = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")}
            os.environ.update(OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
            try:
                with ProcessPoolExecutor(workers) as pool:
                    for _ in pool.map(_sample_job, todo, chunksize=2):
                        bar.update()
            finally:
                for k, v in env.items():
                    os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
        else:
            for job in todo:
                _sample_job(job)
                bar.update()
    bar.close()
    return [Path(j[3]) for j in jobs]


def _geometry_record(geometry: GeometryConfig) -> dict:
    """``geometry`` as plain JSON values (tuples as lists), as ``geometry.json`` holds it."""
    return json.loads(json.dumps(to_dict(geometry)))


def _check_sample_geometry(out_dir: Path, geometry: dict) -> None:
    """Record ``geometry`` in ``out_dir/geometry.json``, or refuse a folder made with
    another one. A folder of samples from before the record holds default-geometry samples."""
    record = out_dir / "geometry.json"
    if record.exists():
        try:
            held = json.loads(record.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{record}: cannot read it ({exc}); delete the samples folder to prepare them "
                              "again") from None
    elif any(out_dir.glob("*.npz")):
        held = _geometry_record(GeometryConfig())
    else:
        held = None
    if held is not None and held != geometry:
        changed = sorted(k for k in set(held) | set(geometry) if held.get(k) != geometry.get(k))
        raise ConfigError(f"{out_dir} holds samples prepared with another geometry configuration (differs in "
                          f"{', '.join(changed)}); use another out_dir")
    if not record.exists():
        atomic_write_text(record, json.dumps(geometry, indent=1, sort_keys=True))


def load_sample(path: str | Path) -> dict[str, np.ndarray]:
    """A cached sample (raises :class:`DataError` naming a damaged file)."""
    try:
        with np.load(path) as z:
            return {k: z[k] for k in ("rgb", "depth", "gt", "geo", "geo_sigma", "prov", "region")}
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise DataError(path, f"cannot read this training sample ({type(exc).__name__}: {exc}); delete it to "
                              "have it prepared again") from None


def sample_arrays(sample: dict[str, np.ndarray], rim: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Features, log geometry depth, log true depth and the hole code: 0 where no hole
    with ground truth, else 1 + the region (:data:`REGION_RANGE`, :data:`REGION_OTHER`)."""
    x = residual_features(sample["rgb"], sample["depth"], sample["geo"], sample["geo_sigma"], sample["prov"], rim)
    gt = sample["gt"].astype(np.float32)
    log_geo = np.log(np.maximum(sample["geo"].astype(np.float32), _MIN_DEPTH))
    log_gt = np.log(np.maximum(gt, _MIN_DEPTH))
    hole = (sample["depth"] <= 0) & (gt > 0)
    code = np.where(hole, 1 + np.asarray(sample["region"], np.int64), 0).astype(np.int8)
    return x, log_geo[None], log_gt[None], code[None]


def batch(samples: list[tuple[np.ndarray, ...]], crop: tuple[int, int] | None,
          rng: np.random.Generator | None) -> list[torch.Tensor]:
    """Stack samples' arrays, each randomly cropped to ``crop`` and flipped with ``rng``."""
    out: list[list[np.ndarray]] = [[] for _ in range(4)]
    for arrays in samples:
        if crop is not None and rng is not None:
            h, w = arrays[0].shape[-2:]
            top, left = int(rng.integers(0, h - crop[0] + 1)), int(rng.integers(0, w - crop[1] + 1))
            arrays = tuple(a[:, top:top + crop[0], left:left + crop[1]] for a in arrays)
            if rng.random() < 0.5:
                arrays = tuple(a[:, :, ::-1] for a in arrays)
        for lst, a in zip(out, arrays):
            lst.append(np.ascontiguousarray(a))
    return [torch.from_numpy(np.stack(lst)) for lst in out]


def residual_loss(net, x: torch.Tensor, log_geo: torch.Tensor, log_gt: torch.Tensor, code: torch.Tensor,
                  likelihood: str = "laplace") -> torch.Tensor:
    """The training loss on a batch (``code`` from :func:`sample_arrays`).

    One correction: :func:`log_depth_nll` on every hole pixel. With causes: each cause's
    correction on the holes of that cause, plus the binary cross-entropy of the range
    probability on all hole pixels.
    """
    holes = code > 0
    if not net.causes:
        r, b = net(x)
        return log_depth_nll(r, b, log_geo, log_gt, holes, likelihood)
    parts = net.components(x)
    in_range = code == 1 + REGION_RANGE
    loss = (log_depth_nll(parts["r"][:, 0:1], parts["b"][:, 0:1], log_geo, log_gt, in_range, likelihood)
            + log_depth_nll(parts["r"][:, 1:2], parts["b"][:, 1:2], log_geo, log_gt, holes & ~in_range, likelihood))
    if holes.any():
        loss = loss + F.binary_cross_entropy_with_logits(parts["range_logit"][holes], in_range[holes].float())
    return loss


def log_depth_nll(r: torch.Tensor, b: torch.Tensor, log_geo: torch.Tensor, log_gt: torch.Tensor,
                  mask: torch.Tensor, likelihood: str = "laplace") -> torch.Tensor:
    """Mean negative log-likelihood of the log-depth error ``log_geo + r - log_gt`` with
    scale ``b`` over ``mask`` (Laplace or Gaussian, constants dropped)."""
    e = log_geo + r - log_gt
    nll = e.abs() / b if likelihood == "laplace" else 0.5 * (e / b) ** 2
    nll = nll + torch.log(b)
    m = mask.bool()
    return nll[m].mean() if m.any() else (r * 0).sum()


# --------------------------------------------------------------------------- training


def validate(net, model_config: ResidualModelConfig, samples: list[tuple[np.ndarray, ...]],
             regions: list[np.ndarray]) -> dict[str, float]:
    """Hole-pixel RMSE (m) of the network and of the geometry per region, and the share
    within 1 / 2 sigma, over whole validation frames."""
    acc: dict[str, list[float]] = {}
    net.eval()
    for (x, log_geo, log_gt, hole_code), region in zip(samples, regions):
        hole = hole_code > 0
        r, b = run_residual_net(net, torch.from_numpy(x)[None])
        z = np.exp(log_geo[0] + r[0, 0].numpy())
        sigma = z * b[0, 0].numpy() * model_config.sigma_per_scale
        gt, geo = np.exp(log_gt[0]), np.exp(log_geo[0])
        for code, name in ((REGION_RANGE, "range"), (REGION_OTHER, "other")):
            m = hole[0] & (region == code)
            if not m.any():
                continue
            e = np.abs(z[m] - gt[m])
            a = acc.setdefault(name, [0.0, 0.0, 0.0, 0.0, 0.0])
            a[0] += float((e ** 2).sum())
            a[1] += float(((geo[m] - gt[m]) ** 2).sum())
            a[2] += float((e <= sigma[m]).sum())
            a[3] += float((e <= 2 * sigma[m]).sum())
            a[4] += float(m.sum())
    out = {}
    for name, (se, se_geo, c1, c2, n) in acc.items():
        out[f"{name}_rmse"] = math.sqrt(se / n)
        out[f"{name}_rmse_geometry"] = math.sqrt(se_geo / n)
        out[f"{name}_within_1sigma"] = c1 / n
        out[f"{name}_within_2sigma"] = c2 / n
    return out


def _state_path(out_dir: Path) -> Path:
    return out_dir / "last.pt"


def _save_state(path: Path, net, optimizer, scheduler, step: int, config: ResidualTrainConfig) -> None:
    save_checkpoint(path, {"format": "pdcmap-residual-training", "step": step, "weights": net.state_dict(),
                           "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                           "config": to_dict(config)})


def _load_state(path: Path) -> dict:
    state = read_torch_file(path, "training state")
    if not isinstance(state, dict) or state.get("format") != "pdcmap-residual-training":
        raise CheckpointError(path, "not a residual training state (expected last.pt of pdcmap train-residual)")
    return state


def _batches(config: ResidualTrainConfig, n: int, start: int) -> Iterator[tuple[int, np.random.Generator, np.ndarray]]:
    for step in range(start + 1, config.steps + 1):
        rng = np.random.default_rng([config.seed, step])
        yield step, rng, rng.integers(0, n, config.batch_size)


def train_residual(config: ResidualTrainConfig, resume: bool = False) -> Path:
    """Run both stages (module docstring); returns the path of ``model.pt``.

    Raises
    ------
    DataError
        A training or validation sequence is missing or has no ground truth.
    CheckpointError
        ``resume`` with a damaged ``last.pt`` or one of another configuration.
    """
    out_dir = Path(config.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    train_files = prepare_samples(find_sequences(config.train), out_dir / "samples" / "train",
                                  config.frames_per_sequence, config.variants, config.seed, config.workers,
                                  config.progress, "train samples", config.geometry)
    val_files = prepare_samples(find_sequences(config.val), out_dir / "samples" / "val",
                                config.frames_per_sequence, config.variants, config.seed + 10_000,
                                config.workers, config.progress, "val samples",
                                config.geometry) if config.val else []
    threads = torch.get_num_threads()
    if config.threads:
        torch.set_num_threads(config.threads)
    try:
        return _train(config, resume, out_dir, train_files, val_files)
    finally:
        torch.set_num_threads(threads)


def _train(config: ResidualTrainConfig, resume: bool, out_dir: Path, train_files: list[Path],
           val_files: list[Path]) -> Path:
    """The training stage of :func:`train_residual` on prepared samples."""
    torch.manual_seed(config.seed)
    train = [sample_arrays(load_sample(p), config.model.rim) for p in train_files]
    net = config.model.build()
    optimizer = torch.optim.Adam(net.parameters(), lr=config.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: 0.5 * (1.0 + math.cos(math.pi * min(s, config.steps) / config.steps)))
    start = 0
    state_path = _state_path(out_dir)
    if resume and state_path.exists():
        state = _load_state(state_path)
        if state["config"].get("model") != to_dict(config.model):
            raise CheckpointError(state_path, "was written for another model configuration; start afresh "
                                              "without --resume or use another out_dir")
        net.load_state_dict(state["weights"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        start = int(state["step"])
    interrupted = []
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
    bar = tqdm(total=config.steps, initial=start, desc="train residual", unit="step", disable=not config.progress)
    step = start
    started = time.time()
    try:
        net.train()
        for step, rng, idx in _batches(config, len(train), start):
            x, log_geo, log_gt, code = batch([train[i] for i in idx], config.crop, rng)
            loss = residual_loss(net, x.contiguous(memory_format=torch.channels_last), log_geo, log_gt, code,
                                 config.model.likelihood)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"non-finite loss at step {step}; lower lr (now {config.lr})")
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            optimizer.step()
            scheduler.step()
            bar.update()
            bar.set_postfix(loss=f"{loss.item():.3f}")
            if step % config.save_every == 0 or interrupted:
                _save_state(state_path, net, optimizer, scheduler, step, config)
            if interrupted:
                raise TrainingInterrupted(f"stopped at step {step} of {config.steps}; {state_path} holds the "
                                          "state: continue with --resume")
    finally:
        signal.signal(signal.SIGINT, previous)
        bar.close()
    _save_state(state_path, net, optimizer, scheduler, step, config)
    metrics = {}
    if val_files:
        val = [load_sample(p) for p in val_files]
        metrics = validate(net, config.model, [sample_arrays(s, config.model.rim) for s in val],
                           [s["region"] for s in val])
    return save_residual_model(out_dir / "model.pt", net, config.model, {
        "steps": config.steps, "train_samples": len(train_files), "val_samples": len(val_files),
        "train_config": to_dict(config), "validation": metrics, "train_seconds_this_run": time.time() - started})
