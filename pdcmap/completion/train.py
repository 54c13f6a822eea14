"""Training of the normal, boundary and completion networks (``pdcmap train``).

Stages run in order: ``aux`` (normal and boundary networks, jointly) then
``completion`` (the completion network and its boundary-consistency module, fed with
the frozen auxiliary networks' predictions); a configuration may list several
completion stages (e.g. small crops first, then full frames). Each stage has its own
Adam optimiser (weight decay 1e-3) and learning-rate schedule.

Robustness:

- Atomic checkpoints (``last.pt``) every ``checkpoint_every`` steps, at every epoch end
  and on SIGINT / SIGTERM, holding weights, optimiser, scheduler, progress, best-epoch
  records and the torch / numpy / python RNG states; ``resume=True`` continues from it.
  Batches and augmentations are functions of (seed, stage, epoch, index), so a resumed
  CPU run reaches bit-identical weights as an uninterrupted one.
- Validation after every epoch (RMSE / MAE on all and on hole pixels, AUSE,
  calibration, mean sigma ratio), logged to ``log.csv`` and TensorBoard; the best
  completion epoch by ``select_metric`` is kept as ``best.pt`` and exported as the
  model checkpoint ``model.pt`` at the end.
- DistributedDataParallel under ``torchrun`` (gloo on CPU, NCCL on CUDA); rank 0
  validates, logs and writes.
"""

from __future__ import annotations

import csv
import math
import os
import random
import signal
import threading
import time
import warnings
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from tqdm.auto import tqdm

from pdcmap.completion.checkpoint import (
    check_architecture,
    load_checkpoint,
    load_network,
    make_checkpoint,
    save_checkpoint,
)
from pdcmap.completion.config import StageConfig, TrainConfig
from pdcmap.completion.dataset import CompletionDataset, EpochBatches, split_folders
from pdcmap.completion.inputs import aux_input, boundary_probabilities, completion_input
from pdcmap.completion.loss import CompletionLoss, boundary_loss, normals_loss
from pdcmap.completion.metrics import CompletionMetrics
from pdcmap.completion.networks import build_networks
from pdcmap.config import save_yaml, to_dict
from pdcmap.errors import CheckpointError, ConfigError, DataError
from pdcmap.io_utils import atomic_write_text

LAST, BEST, MODEL = "last.pt", "best.pt", "model.pt"
MAX_BAD_STEPS = 20  # consecutive non-finite steps before a run gives up
LOG_FIELDS = ["wall_time", "stage", "epoch", "step", "split", "name", "value"]


# --- environment ----------------------------------------------------------------------

def cpu_supports_bf16() -> bool:
    """Whether this CPU has native bf16 matrix units (AMX or AVX512-BF16)."""
    cpu = getattr(torch, "cpu", None)
    for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"):
        fn = getattr(cpu, probe, None)
        try:
            if fn is not None and fn():
                return True
        except Exception:  # private probes may vanish between torch versions
            continue
    return False


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` -> the process's CUDA device if available, else CPU."""
    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r} requested but CUDA is not available")
    return device


def resolve_amp(mode: str, device: torch.device) -> bool:
    """Whether to use bf16 autocast: ``auto`` only where bf16 is fast on this hardware."""
    if mode == "off":
        return False
    if mode == "bf16":
        return True
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return cpu_supports_bf16()


def rng_state() -> dict[str, Any]:
    """torch, numpy (legacy global) and python RNG states, in torch.load-safe types."""
    np_state = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"key": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached": float(np_state[4])},
        "python": _python_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def _python_state() -> dict[str, Any]:
    version, key, gauss = random.getstate()
    return {"version": version, "key": torch.tensor(key, dtype=torch.int64), "gauss": gauss}


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["key"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    py = state["python"]
    random.setstate((int(py["version"]), tuple(int(v) for v in py["key"].tolist()), py["gauss"]))
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    owns_group: bool = False  # we initialised the process group (and destroy it at the end)

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(device_name: str) -> DistInfo:
    """Join the ``torchrun`` process group if ``WORLD_SIZE`` > 1 (gloo on CPU, NCCL on CUDA)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    owns = False
    if not dist.is_initialized():
        device = resolve_device(device_name, local)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        owns = True
    return DistInfo(rank, world, local, owns)


# --- logging --------------------------------------------------------------------------

class RunLog:
    """CSV (long format: one metric per row) and TensorBoard logs of a run (rank 0)."""

    def __init__(self, out_dir: Path, enabled: bool, tensorboard: bool, resume_step: int | None):
        self.enabled = enabled
        self.path = out_dir / "log.csv"
        self.writer = None
        if not enabled:
            return
        if resume_step is not None and self.path.is_file():
            # Drop rows written after the checkpoint we resume from (they will be redone).
            with open(self.path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= resume_step]
            text = ",".join(LOG_FIELDS) + "\n" + "".join(
                ",".join(str(r[k]) for k in LOG_FIELDS) + "\n" for r in rows)
            atomic_write_text(self.path, text)
        elif resume_step is None:
            atomic_write_text(self.path, ",".join(LOG_FIELDS) + "\n")
        if tensorboard:
            # Optional extra (pdcmap[train]): imported only when a run asks for TensorBoard.
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(out_dir / "tb"), purge_step=resume_step)

    def log(self, stage: str, epoch: int, step: int, split: str, values: dict[str, float]) -> None:
        if not self.enabled:
            return
        now = f"{time.time():.3f}"
        with open(self.path, "a", newline="") as fh:
            w = csv.writer(fh)
            for name, value in values.items():
                w.writerow([now, stage, epoch, step, split, name, f"{float(value):.6g}"])
        if self.writer is not None:
            for name, value in values.items():
                if math.isfinite(float(value)):
                    self.writer.add_scalar(f"{split}/{stage}/{name}", float(value), step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


# --- trainable wrappers (what DDP wraps) ----------------------------------------------

class AuxModel(nn.Module):
    """Normal and boundary networks trained jointly."""

    def __init__(self, normals: nn.Module, boundaries: nn.Module, depth_norm_m: float,
                 class_weights: list[float]):
        super().__init__()
        self.normals = normals
        self.boundaries = boundaries
        self.depth_norm_m = depth_norm_m
        self.register_buffer("class_weights", torch.tensor(class_weights, dtype=torch.float32),
                             persistent=False)

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        n = self.normals(aux_input(batch["rgb"], batch["depth"], self.depth_norm_m)).float()
        logits = self.boundaries(batch["rgb"])
        ln = normals_loss(n, batch["normals_gt"])
        lb = boundary_loss(logits, batch["boundary_gt"], self.class_weights)
        return ln + lb, {"normals": ln.detach(), "boundaries": lb.detach()}


class CompletionModel(nn.Module):
    """Completion network plus its loss (holding the boundary-consistency network)."""

    def __init__(self, completion: nn.Module, loss: CompletionLoss):
        super().__init__()
        self.completion = completion
        self.loss = loss

    def forward(self, x: torch.Tensor, depth_gt: torch.Tensor,
                teacher: tuple[torch.Tensor, torch.Tensor] | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        depth, sigma = self.completion(x)
        if teacher is None:
            return self.loss(depth, sigma, depth_gt)
        return self.loss(depth, sigma, depth_gt, teacher)


# --- the trainer ----------------------------------------------------------------------

@dataclass
class Progress:
    """Where a run is; stored in checkpoints."""

    stage: int = 0
    epoch: int = 0
    step_in_epoch: int = 0
    global_step: int = 0
    train_seconds: float = 0.0  # optimiser steps only
    wall_seconds: float = 0.0  # including validation and checkpoints
    best_aux: float = math.inf
    best_aux_epoch: int = -1
    best_completion: float = math.inf
    best_completion_stage: int = -1
    best_completion_epoch: int = -1
    best_metrics: dict = field(default_factory=dict)


class TrainingInterrupted(KeyboardInterrupt):
    """Raised after a checkpoint was written on SIGINT / SIGTERM or ``stop_after_steps``."""


def _stage_kind(name: str) -> str:
    return "aux" if name == "aux" else "completion"


@dataclass
class StageRun:
    """A stage being trained: what it trains, with which optimiser and schedule."""

    index: int  # position in ``Trainer.stages``
    name: str
    config: StageConfig
    model: nn.Module  # AuxModel or CompletionModel
    train_model: nn.Module  # ``model``, or its DistributedDataParallel wrapper
    params: list[nn.Parameter]  # what the optimiser updates (and the gradient clip sees)
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    steps_per_epoch: int

    @property
    def kind(self) -> str:
        """``aux`` or ``completion``."""
        return _stage_kind(self.name)


class RunningMeans:
    """Training values summed between two log rows (skipped steps left out)."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.count = 0

    def add(self, values: dict[str, float]) -> None:
        for k, v in values.items():
            self.sums[k] = self.sums.get(k, 0.0) + v
        self.count += 1

    def pop(self) -> dict[str, float]:
        """The means since the last call; starts over."""
        means = {k: v / self.count for k, v in self.sums.items()}
        self.sums, self.count = {}, 0
        return means


class Trainer:
    """Runs a :class:`TrainConfig`.

    Parameters
    ----------
    config : TrainConfig
    resume : bool
        Continue from ``out_dir/last.pt``.
    stop_after_steps : int, optional
        Stop (as if killed, without a final checkpoint) after this many optimiser steps
        of this invocation; for tests of resumption.
    train_data, val_data : CompletionDataset, optional
        Use these instead of the folders named in ``config.data``.
    metadata : dict, optional
        Recorded in every checkpoint's metadata (e.g. what the data sets are when they
        are not ``config.data``'s folders).
    """

    def __init__(self, config: TrainConfig, resume: bool = False, stop_after_steps: int | None = None,
                 train_data: CompletionDataset | None = None, val_data: CompletionDataset | None = None,
                 metadata: dict[str, Any] | None = None):
        self.config = cfg = config
        self.extra_metadata = dict(metadata or {})
        self.dist = init_distributed(cfg.device)
        self.device = resolve_device(cfg.device, self.dist.local_rank)
        if cfg.threads > 0:
            torch.set_num_threads(cfg.threads)
        self.amp = resolve_amp(cfg.amp, self.device)
        self.channels_last = cfg.channels_last == "on" or (cfg.channels_last == "auto" and self.amp)
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)
            torch.backends.cudnn.benchmark = False
            torch.backends.cudnn.deterministic = True
        self.stop_after_steps = stop_after_steps
        self.out_dir = Path(cfg.out_dir)
        self.stages = self._stage_list()
        self.progress = Progress()
        self._interrupt = False
        self._steps_this_run = 0
        self._bad_steps = 0
        self._t_mark = time.perf_counter()

        seed_everything(cfg.seed)
        nets = build_networks(cfg.model)
        self.nets = {k: v.to(self.device) for k, v in nets.items()}
        if self.channels_last:
            for net in self.nets.values():
                net.to(memory_format=torch.channels_last)
        self.loss = CompletionLoss(cfg.loss, self.nets["bc"], cfg.model.depth_norm_m).to(self.device)
        self.aux_best_state: dict[str, dict] | None = None
        # States read from the checkpoint resumed from, applied when the first stage starts.
        self._resume_optim: tuple[dict | None, dict | None] | None = None
        self._resume_rng: dict[str, Any] | None = None

        self.train_data = train_data if train_data is not None else self._dataset("train")
        self.val_data = val_data if val_data is not None else self._dataset("val", required=False)
        if len(self.train_data) < cfg.batch_size * self.dist.world:
            raise DataError(None, f"training set has {len(self.train_data)} frames, fewer than one global "
                                  f"batch of {cfg.batch_size * self.dist.world}")

        last = self.out_dir / LAST
        if resume:
            if not last.is_file():
                raise CheckpointError(last, "nothing to resume: no checkpoint in the run folder")
            self._restore(load_checkpoint(last, kind="training"))
        else:
            if last.is_file():
                raise ConfigError(f"{self.out_dir} already holds a training run ({LAST}); "
                                  "pass --resume to continue it or choose another out_dir")
            self._initialise_from_checkpoints()
        if self.dist.main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            save_yaml(cfg, self.out_dir / "config.yaml")
        self.log = RunLog(self.out_dir, self.dist.main, cfg.tensorboard,
                          self.progress.global_step if resume else None)

    # -- setup helpers

    def _stage_list(self) -> list[tuple[str, StageConfig]]:
        cfg = self.config
        stages = []
        if cfg.aux.epochs > 0 and not (cfg.aux_from or cfg.init_from):
            stages.append(("aux", cfg.aux))
        for name in ("completion", "finetune"):
            stage = getattr(cfg, name)
            if stage.epochs > 0:
                stages.append((name, stage))
        if not stages:
            raise ConfigError("nothing to train: every stage has 0 epochs")
        if not any(n == "aux" for n, _ in stages) and not (cfg.aux_from or cfg.init_from):
            raise ConfigError("the completion stage needs trained normal and boundary networks: "
                              "give the aux stage epochs, or aux_from / init_from")
        return stages

    def _dataset(self, split: str, required: bool = True) -> CompletionDataset | None:
        d = self.config.data
        m = self.config.model
        paths = d.train if split == "train" else d.val
        if not paths:
            if not d.root:
                if required:
                    raise ConfigError("no training data: set data.root or data.train")
                return None
            root_split = Path(d.root) / split
            if not root_split.is_dir():
                if required:
                    raise DataError(root_split, "data set split folder not found")
                return None
            paths = [str(p) for p in split_folders(d.root, split)]
        if split == "train":
            return CompletionDataset(paths, m.image_width, tuple(d.size), augment=d.augment,
                                     max_frames=d.max_train_frames, multiple=m.multiple)
        return CompletionDataset(paths, m.image_width, None, augment=False,
                                 max_frames=d.max_val_frames, multiple=m.multiple)

    def _initialise_from_checkpoints(self) -> None:
        cfg = self.config
        if cfg.init_from:
            ckpt = load_checkpoint(cfg.init_from, kind="model")
            check_architecture(ckpt, cfg.model)
            if cfg.model.variant == "frozen":
                load_network(self.nets["completion"], ckpt, "completion", prefix="encoder.")
                load_network(self.nets["completion"], ckpt, "completion", prefix="depth_decoder.")
            else:
                load_network(self.nets["completion"], ckpt, "completion")
            if "bc" in ckpt["networks"]:
                load_network(self.nets["bc"], ckpt, "bc")
            if not cfg.aux_from:
                load_network(self.nets["normals"], ckpt, "normals")
                load_network(self.nets["boundaries"], ckpt, "boundaries")
        if cfg.aux_from:
            ckpt = load_checkpoint(cfg.aux_from, kind="model")
            load_network(self.nets["normals"], ckpt, "normals")
            load_network(self.nets["boundaries"], ckpt, "boundaries")

    # -- checkpoints

    def _state(self, optimizer, scheduler) -> dict[str, Any]:
        p = self.progress
        return {
            "progress": {k: (v if not isinstance(v, float) or math.isfinite(v) else str(v))
                         for k, v in vars(p).items()},
            "optimizer": optimizer.state_dict() if optimizer is not None else None,
            "scheduler": scheduler.state_dict() if scheduler is not None else None,
            "rng": rng_state(),
            "aux_best": self.aux_best_state,
            "world": self.dist.world,
            "stages": [name for name, _ in self.stages],
        }

    def _metadata(self) -> dict[str, Any]:
        p = self.progress
        return {
            "train_seconds": round(p.train_seconds, 1),
            "wall_seconds": round(p.wall_seconds, 1),
            "stages": {name: to_dict(stage) for name, stage in self.stages},
            "global_step": p.global_step,
            "train_frames": len(self.train_data),
            "val_frames": len(self.val_data) if self.val_data is not None else 0,
            "best_completion_epoch": [p.best_completion_stage, p.best_completion_epoch],
            "best_metrics": p.best_metrics,
            "select_metric": self.config.select_metric,
            "data": to_dict(self.config.data),
            "device": str(self.device),
            "amp_bf16": self.amp,
            "world_size": self.dist.world,
            **self.extra_metadata,
        }

    def _tick(self) -> None:
        """Add the wall time since the last call to ``progress.wall_seconds``."""
        now = time.perf_counter()
        self.progress.wall_seconds += now - self._t_mark
        self._t_mark = now

    def _save_last(self, optimizer, scheduler) -> None:
        self._tick()
        if not self.dist.main:
            return
        ckpt = make_checkpoint("training", self.config.model, self.nets, metadata=self._metadata(),
                               train_config=to_dict(self.config), state=self._state(optimizer, scheduler))
        save_checkpoint(self.out_dir / LAST, ckpt)

    def _save_model(self, name: str, extra: dict | None = None) -> Path:
        nets = {k: self.nets[k] for k in ("normals", "boundaries", "completion", "bc")}
        ckpt = make_checkpoint("model", self.config.model, nets, metadata={**self._metadata(), **(extra or {})},
                               train_config=to_dict(self.config))
        return save_checkpoint(self.out_dir / name, ckpt)

    def _restore(self, ckpt: dict[str, Any]) -> None:
        check_architecture(ckpt, self.config.model)
        for name, net in self.nets.items():
            load_network(net, ckpt, name)
        state = ckpt.get("state") or {}
        if state.get("world", 1) != self.dist.world:
            raise CheckpointError(ckpt["path"], f"checkpoint was written by a run of {state.get('world')} "
                                                f"processes; resume it with the same number (now {self.dist.world})")
        seed = (ckpt.get("train_config") or {}).get("seed")
        if seed is not None and seed != self.config.seed:
            # The batches are drawn from the seed: a changed seed would splice two runs.
            raise CheckpointError(ckpt["path"], f"checkpoint was written by a run with seed {seed}; resume it "
                                                f"with the same seed (now {self.config.seed})")
        done = state.get("stages", [])[:state["progress"]["stage"] + 1]
        now = [name for name, _ in self.stages][:len(done)]
        if done != now:
            raise CheckpointError(ckpt["path"], f"the run's stages so far {done} differ from the configuration's "
                                                f"{[name for name, _ in self.stages]}; resume with the same stages")
        prog = dict(state["progress"])
        for k, v in prog.items():
            if isinstance(v, str) and v in ("inf", "-inf", "nan"):
                prog[k] = float(v)
        self.progress = Progress(**prog)
        self.aux_best_state = state.get("aux_best")
        self._resume_optim = (state.get("optimizer"), state.get("scheduler"))
        self._resume_rng = state["rng"]

    def _apply_resumed_state(self, optimizer: torch.optim.Optimizer,
                             scheduler: torch.optim.lr_scheduler.LambdaLR) -> None:
        """Load the optimiser, scheduler and RNG states :meth:`_restore` read (once, into the
        first stage this invocation runs; a checkpoint from a stage boundary has no
        optimiser state)."""
        if self._resume_optim is not None and self._resume_optim[0] is not None:
            optimizer.load_state_dict(self._resume_optim[0])
            scheduler.load_state_dict(self._resume_optim[1])
        self._resume_optim = None
        if self._resume_rng is not None:
            set_rng_state(self._resume_rng)
            self._resume_rng = None

    # -- the loop

    def _trainable(self, kind: str) -> tuple[nn.Module, list[nn.Parameter]]:
        cfg = self.config
        if kind == "aux":
            model = AuxModel(self.nets["normals"], self.nets["boundaries"], cfg.model.depth_norm_m,
                             cfg.loss.boundary_class_weights).to(self.device)
            for p in model.parameters():
                p.requires_grad_(True)
            for name in ("completion", "bc"):
                for p in self.nets[name].parameters():
                    p.requires_grad_(False)
        else:
            model = CompletionModel(self.nets["completion"], self.loss)
            for name in ("normals", "boundaries"):
                for p in self.nets[name].parameters():
                    p.requires_grad_(False)
            for p in model.parameters():
                p.requires_grad_(True)
            if cfg.model.variant == "frozen":
                for p in self.nets["completion"].depth_parameters():
                    p.requires_grad_(False)
            if cfg.loss.lambda_bc == 0:  # unused: DDP requires every trained parameter to get a gradient
                for p in self.nets["bc"].parameters():
                    p.requires_grad_(False)
        params = [p for p in model.parameters() if p.requires_grad]
        return model, params

    def _train_mode(self, model: nn.Module) -> None:
        """Train mode for what this stage trains, eval mode for everything frozen (so
        spectral norms of frozen layers do not run power iterations)."""
        for net in self.nets.values():
            net.eval()
        model.train()
        if isinstance(model, CompletionModel) and self.config.model.variant == "frozen":
            self.nets["completion"].encoder.eval()
            self.nets["completion"].depth_decoder.eval()

    @staticmethod
    def _lr_lambda(stage: StageConfig, total_steps: int):
        def factor(step: int) -> float:
            if stage.schedule == "constant":
                return 1.0
            warm = min(stage.warmup_steps, max(1, total_steps // 10))
            if step < warm:
                return (step + 1) / warm
            t = min(1.0, (step - warm) / max(1, total_steps - warm))
            return stage.min_lr_factor + (1 - stage.min_lr_factor) * 0.5 * (1 + math.cos(math.pi * t))
        return factor

    def _to_device(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        out = {}
        for k, v in batch.items():
            v = v.to(self.device, non_blocking=True)
            if self.channels_last and v.ndim == 4 and v.dtype.is_floating_point:
                v = v.contiguous(memory_format=torch.channels_last)
            out[k] = v
        return out

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16) if self.amp else nullcontext()

    @torch.no_grad()
    def _aux_predictions(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        cfg = self.config.model
        with self._autocast():
            normals = self.nets["normals"](aux_input(batch["rgb"], batch["depth"], cfg.depth_norm_m)).float()
            boundary = boundary_probabilities(self.nets["boundaries"](batch["rgb"]))
        return completion_input(batch["rgb"], batch["depth"], normals, boundary, cfg.depth_norm_m)

    def _loader(self, batches: EpochBatches) -> Iterator[dict[str, torch.Tensor]]:
        workers = self.config.data.workers
        loader = torch.utils.data.DataLoader(self.train_data, batch_sampler=batches, num_workers=workers,
                                             pin_memory=self.device.type == "cuda")
        return iter(loader)

    @contextmanager
    def _signals(self):
        """Turn SIGINT / SIGTERM into a checkpoint at the next step boundary."""
        def handler(signum, frame):
            self._interrupt = True

        if not threading_main():
            yield
            return
        old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    def _all_finite(self, value: torch.Tensor) -> bool:
        """Whether ``value`` is finite in every process."""
        ok = torch.isfinite(value.detach().float()).all().reshape(1).float().to(self.device)
        if self.dist.world > 1:
            dist.all_reduce(ok, op=dist.ReduceOp.MIN)
        return bool(ok.item() > 0)

    def _interrupted(self) -> bool:
        flag = self._interrupt
        if self.dist.world > 1:
            t = torch.tensor([1.0 if flag else 0.0], device=self.device)  # NCCL needs device tensors
            dist.all_reduce(t, op=dist.ReduceOp.MAX)
            flag = bool(t.item() > 0)
        return flag

    def request_stop(self) -> None:
        """Checkpoint and stop at the next step boundary, as on SIGTERM.

        Safe to call from another thread (a deadline timer, say): :meth:`run` then raises
        :class:`TrainingInterrupted` after writing ``last.pt``.
        """
        self._interrupt = True

    def run(self) -> Path:
        """Train every remaining stage; returns the path of ``model.pt``."""
        with self._signals():
            try:
                return self._run()
            finally:
                self.log.close()
                if self.dist.owns_group and dist.is_initialized():
                    dist.destroy_process_group()

    def _run(self) -> Path:
        """Stage by stage, epoch by epoch, from where ``progress`` stands."""
        p = self.progress
        for si in range(p.stage, len(self.stages)):
            run = self._start_stage(si)
            for epoch in range(p.epoch, run.config.epochs):
                self._train_epoch(run, epoch)
                self._end_epoch(run, epoch)
            self._end_stage(run)
        return self._finish()

    def _start_stage(self, si: int) -> StageRun:
        """What stage ``si`` trains and its optimiser and schedule (with the states of the
        checkpoint resumed from, on the first stage after a resume)."""
        cfg = self.config
        name, stage = self.stages[si]
        model, params = self._trainable(_stage_kind(name))
        train_model: nn.Module = model
        if self.dist.world > 1:
            train_model = nn.parallel.DistributedDataParallel(
                model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        optimizer = torch.optim.Adam(params, lr=stage.lr, weight_decay=stage.weight_decay)
        steps_per_epoch = EpochBatches.steps(len(self.train_data), cfg.batch_size, self.dist.world)
        scheduler = torch.optim.lr_scheduler.LambdaLR(
            optimizer, self._lr_lambda(stage, steps_per_epoch * stage.epochs))
        self._apply_resumed_state(optimizer, scheduler)
        self._train_mode(model)
        return StageRun(si, name, stage, model, train_model, params, optimizer, scheduler, steps_per_epoch)

    def _train_epoch(self, run: StageRun, epoch: int) -> None:
        """The remaining steps of ``epoch``: train, log, checkpoint, stop where asked."""
        cfg = self.config
        p = self.progress
        batches = EpochBatches(len(self.train_data), cfg.batch_size, cfg.seed, run.index, epoch,
                               tuple(run.config.size or cfg.data.size), self.dist.rank, self.dist.world,
                               p.step_in_epoch)
        bar = tqdm(total=run.steps_per_epoch, initial=p.step_in_epoch, disable=not (cfg.progress and self.dist.main),
                   desc=f"{run.name} {epoch + 1}/{run.config.epochs}", unit="step", dynamic_ncols=True)
        running = RunningMeans()
        t_last = time.perf_counter()
        for batch in self._loader(batches):
            values = self._train_step(run, batch, epoch)
            p.step_in_epoch += 1
            p.global_step += 1
            now = time.perf_counter()
            p.train_seconds += now - t_last
            t_last = now
            self._steps_this_run += 1
            if values is not None:
                running.add(values)
            bar.update(1)
            if p.global_step % cfg.log_every == 0 and running.count:
                means = running.pop()
                means["lr"] = run.optimizer.param_groups[0]["lr"]
                bar.set_postfix(loss=f"{means['loss']:.4g}")
                self.log.log(run.name, epoch, p.global_step, "train", means)
            if p.global_step % cfg.checkpoint_every == 0:
                self._save_last(run.optimizer, run.scheduler)
            self._stop_if_asked(run, bar)
        bar.close()

    def _train_step(self, run: StageRun, batch: dict[str, torch.Tensor], epoch: int) -> dict[str, float] | None:
        """One step on ``batch``: forward, loss, backward, clipped optimiser step, scheduler step.

        Returns
        -------
        dict or None
            The loss and its parts (what the log averages), or None where a non-finite
            loss or gradient in any process made the step skip its update.
        """
        batch = self._to_device(batch)
        run.optimizer.zero_grad(set_to_none=True)
        with self._autocast():
            if run.kind == "aux":
                loss, parts = run.train_model(batch)
            else:
                teacher = (batch["teacher_depth"], batch["teacher_sigma"]) if "teacher_depth" in batch else None
                loss, parts = run.train_model(self._aux_predictions(batch), batch["depth_gt"], teacher)
        finite = self._all_finite(loss)
        if finite:
            loss.backward()
            max_norm = run.config.grad_clip if run.config.grad_clip > 0 else float("inf")
            finite = self._all_finite(torch.nn.utils.clip_grad_norm_(run.params, max_norm))
        if finite:
            run.optimizer.step()
            self._bad_steps = 0
        else:
            self._skip_update(run, epoch)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "scheduler stepped before optimizer": a skipped step
            run.scheduler.step()
        if not finite:
            return None
        return {"loss": float(loss.detach()), **{k: float(v) for k, v in parts.items()}}

    def _skip_update(self, run: StageRun, epoch: int) -> None:
        """Drop a non-finite step's gradients (every process alike); give up after
        ``MAX_BAD_STEPS`` such steps in a row."""
        p = self.progress
        run.optimizer.zero_grad(set_to_none=True)
        self._bad_steps += 1
        if self.dist.main:
            tqdm.write(f"{run.name}: non-finite loss or gradient at step {p.global_step + 1}, update skipped")
        if self._bad_steps >= MAX_BAD_STEPS:
            raise FloatingPointError(
                f"{MAX_BAD_STEPS} consecutive non-finite training steps ({run.name}, epoch {epoch}, "
                f"step {p.global_step + 1}); lower the learning rate")

    def _stop_if_asked(self, run: StageRun, bar: tqdm) -> None:
        """Raise :class:`TrainingInterrupted` after ``stop_after_steps`` (as if killed: no
        checkpoint) or on SIGINT / SIGTERM (after a checkpoint)."""
        if self.stop_after_steps is not None and self._steps_this_run >= self.stop_after_steps:
            bar.close()
            raise TrainingInterrupted(f"stopped after {self._steps_this_run} steps")
        if self._interrupted():
            self._save_last(run.optimizer, run.scheduler)
            bar.close()
            raise TrainingInterrupted(f"interrupted at step {self.progress.global_step}; checkpoint saved, "
                                      "continue with --resume")

    def _end_epoch(self, run: StageRun, epoch: int) -> None:
        """Validate, keep the best epoch, checkpoint; back to train mode."""
        p = self.progress
        p.epoch, p.step_in_epoch = epoch + 1, 0
        self._validate_epoch(run, epoch)
        self._save_last(run.optimizer, run.scheduler)
        self._train_mode(run.model)

    def _end_stage(self, run: StageRun) -> None:
        """Back to the best epoch's auxiliary networks (aux stage); checkpoint the stage boundary."""
        p = self.progress
        if run.kind == "aux" and self.aux_best_state is not None:
            for net in ("normals", "boundaries"):
                self.nets[net].load_state_dict(self.aux_best_state[net])
        p.stage, p.epoch, p.step_in_epoch = run.index + 1, 0, 0
        self._save_last(None, None)

    def _finish(self) -> Path:
        self._tick()
        out = self.out_dir / MODEL
        if self.dist.main:
            best = self.out_dir / BEST
            if best.is_file():
                ckpt = load_checkpoint(best, kind="model")
                for name in ("normals", "boundaries", "completion", "bc"):
                    load_network(self.nets[name], ckpt, name)
            self._save_model(MODEL, {"final": True})
        if self.dist.world > 1:
            dist.barrier()
        return out

    # -- validation

    def _validate_epoch(self, run: StageRun, epoch: int) -> None:
        """Validate at an epoch end (rank 0), log the metrics and keep the best epoch."""
        p = self.progress
        has_val = self.val_data is not None and len(self.val_data) > 0
        if self.dist.main and has_val:
            metrics = self.validate(run.kind)
            self.log.log(run.name, epoch, p.global_step, "val", metrics)
            if run.kind == "aux":
                self._keep_best_aux(metrics, epoch)
            else:
                self._keep_best_completion(metrics, run.index, epoch)
            if self.config.progress:
                shown = ", ".join(f"{k} {v:.4g}" for k, v in metrics.items() if k in SHOWN_METRICS)
                tqdm.write(f"{run.name} epoch {epoch + 1}: {shown}")
        if self.dist.world > 1:
            dist.barrier()
        if run.kind == "completion" and not has_val and self.dist.main:
            self._save_model(BEST)  # no validation data: the latest epoch is the best we know

    def _keep_best_aux(self, metrics: dict[str, float], epoch: int) -> None:
        """Remember the auxiliary networks of the epoch with the lowest validation loss."""
        p = self.progress
        if metrics["loss"] < p.best_aux:
            p.best_aux, p.best_aux_epoch = metrics["loss"], epoch
            self.aux_best_state = {n: {k: v.detach().cpu().clone() for k, v in self.nets[n].state_dict().items()}
                                   for n in ("normals", "boundaries")}

    def _keep_best_completion(self, metrics: dict[str, float], si: int, epoch: int) -> None:
        """Write ``best.pt`` when this epoch beats the best by ``select_metric``."""
        p = self.progress
        value = metrics.get(self.config.select_metric, math.nan)
        if not math.isfinite(value):
            raise ConfigError(f"select_metric {self.config.select_metric!r} is not a finite validation "
                              f"metric; available: {sorted(metrics)}")
        if value < p.best_completion:
            p.best_completion, p.best_completion_stage, p.best_completion_epoch = value, si, epoch
            p.best_metrics = {k: float(v) for k, v in metrics.items()}
            self._save_model(BEST)

    @torch.no_grad()
    def validate(self, kind: str) -> dict[str, float]:
        """Validation metrics of the current networks (rank 0, whole validation set)."""
        for net in self.nets.values():
            net.eval()
        loader = torch.utils.data.DataLoader(self.val_data, batch_size=1, num_workers=self.config.data.workers)
        return self._validate_aux(loader) if kind == "aux" else self._validate_completion(loader)

    @torch.no_grad()
    def _validate_aux(self, loader: torch.utils.data.DataLoader) -> dict[str, float]:
        """Mean normal and boundary losses; the normals' mean angular error in degrees."""
        cfg = self.config
        sums = {"normals": 0.0, "boundaries": 0.0}
        aux = AuxModel(self.nets["normals"], self.nets["boundaries"], cfg.model.depth_norm_m,
                       cfg.loss.boundary_class_weights).to(self.device)
        n = 0
        for batch in loader:
            batch = self._to_device(batch)
            with self._autocast():
                _, parts = aux(batch)
            for k in sums:
                sums[k] += float(parts[k])
            n += 1
        out = {k: v / max(n, 1) for k, v in sums.items()}
        out["loss"] = out["normals"] + out["boundaries"]
        out["normals_deg"] = float(np.degrees(np.arccos(np.clip(1 - out["normals"], -1, 1))))
        return out

    @torch.no_grad()
    def _validate_completion(self, loader: torch.utils.data.DataLoader) -> dict[str, float]:
        """Mean loss; RMSE, MAE, AUSE and calibration on all and on hole pixels; mean sigma
        on hole over measured pixels."""
        cfg = self.config
        every = CompletionMetrics(seed=cfg.seed, max_pixels=2_000_000)
        holes = CompletionMetrics(seed=cfg.seed, max_pixels=2_000_000)
        loss_sum, n = 0.0, 0
        sigma_sum = {"hole": 0.0, "valid": 0.0}
        sigma_n = {"hole": 0, "valid": 0}
        for batch in loader:
            batch = self._to_device(batch)
            x = self._aux_predictions(batch)
            with self._autocast():
                depth, sigma = self.nets["completion"](x)
                loss, _ = self.loss(depth.float(), sigma.float(), batch["depth_gt"])
            loss_sum += float(loss)
            n += 1
            d = depth.float().clamp_min(0)[0, 0].cpu().numpy()
            s = sigma.float()[0, 0].cpu().numpy()
            gt = batch["depth_gt"][0, 0].cpu().numpy()
            raw_valid = batch["depth"][0, 0].cpu().numpy() > 0
            gt_valid = gt > 0
            every.update(d, gt, s)
            holes.update(d, gt, s, region=~raw_valid)
            for key, m in (("hole", ~raw_valid & gt_valid), ("valid", raw_valid & gt_valid)):
                sigma_sum[key] += float(s[m].sum())
                sigma_n[key] += int(m.sum())
        ra, rh = every.result(), holes.result()
        out = {"loss": loss_sum / max(n, 1)}
        for key in ("rmse", "mae", "ause_rmse", "ause_rmse_random", "calib_1sigma", "calib_2sigma"):
            out[key] = float(ra.get(key, math.nan))
            out[f"hole_{key}"] = float(rh.get(key, math.nan))
        mean_h = sigma_sum["hole"] / sigma_n["hole"] if sigma_n["hole"] else math.nan
        mean_v = sigma_sum["valid"] / sigma_n["valid"] if sigma_n["valid"] else math.nan
        out["sigma_hole_over_valid"] = mean_h / mean_v if mean_v and math.isfinite(mean_v) else math.nan
        return out


SHOWN_METRICS = ("loss", "normals_deg", "rmse", "hole_rmse", "ause_rmse", "calib_1sigma", "calib_2sigma",
                 "sigma_hole_over_valid")


def threading_main() -> bool:
    """Whether we run in the main thread (signal handlers can only be set there)."""
    return threading.current_thread() is threading.main_thread()

def train(config: TrainConfig, resume: bool = False, **kwargs) -> Path:
    """Run a training configuration; returns the path of the final ``model.pt``."""
    return Trainer(config, resume=resume, **kwargs).run()
