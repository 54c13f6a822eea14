"""Training of the learned lower bound (:mod:`pdcmap.completion.bound`): ``pdcmap train-bound``.

A :class:`~pdcmap.completion.bound.LowerBoundHead` learns on a frozen completion model,
from synthetic sequences seen three ways (their own holes, a range cut at the sequence's
own depth quantiles, holes transplanted from another frame), every hidden pixel scored
against the synthetic ground truth. Batches are a function of the seed and the step, so a
resumed run continues the same sequence of batches.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from pdcmap.completion.adapt import range_cuts
from pdcmap.completion.bound import LEVELS, LowerBoundHead, check_levels, pinball_loss, save_bound
from pdcmap.completion.checkpoint import read_torch_file, save_checkpoint
from pdcmap.completion.dataset import CompletionDataset, find_sequences, open_folder
from pdcmap.completion.heads import network_outputs
from pdcmap.completion.pipeline import DEFAULT_MODEL, CompletionPipeline
from pdcmap.config import load_yaml, to_dict
from pdcmap.data.hide import HiddenSequence, HideMode
from pdcmap.errors import CheckpointError, ConfigError

_MIN_DEPTH = 1e-2  # m; floor of every depth before a log


@dataclass
class HeadTrainConfig:
    """Training of a head on a frozen completion model (YAML-loadable); what
    :class:`BoundTrainConfig` and the beyond-range head's configuration share.

    Attributes
    ----------
    checkpoint : str
        The completion model ("" = the shipped default); it stays frozen.
    train : list of str
        Synthetic sequences (folders, or folders of sequences) with ground truth.
    out : str
        The head file to write; ``out + ".last.pt"`` holds the state to resume from.
    steps, batch_size, lr, crop
        Adam steps, batch, learning rate, training crop (height, width) at model scale.
    max_samples : int
        Frames drawn (evenly) from all views (own holes, range cuts, transplanted holes).
    range_quantiles : list of float
        Range cuts at these quantiles of each sequence's measured depth, one per
        sequence in turn (as ``pdcmap adapt`` hides real depth).
    seed, threads, workers, progress, save_every
    """

    checkpoint: str = ""
    train: list[str] = field(default_factory=lambda: ["data/synth/train"])
    out: str = "runs/head/head.pt"
    steps: int = 800
    batch_size: int = 8
    lr: float = 1e-3
    crop: list[int] = field(default_factory=lambda: [128, 160])
    max_samples: int = 3200
    range_quantiles: list[float] = field(default_factory=lambda: [0.3, 0.55, 0.8])
    seed: int = 0
    threads: int = 2
    workers: int = 1
    progress: bool = True
    save_every: int = 100

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "max_samples", "threads", "save_every"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ConfigError(f"lr must be positive, got {self.lr}")
        if len(self.crop) != 2 or min(self.crop) < 16:
            raise ConfigError(f"crop must be [height, width], each >= 16, got {self.crop}")
        if any(not 0 < q < 1 for q in self.range_quantiles):
            raise ConfigError(f"range_quantiles must lie in (0, 1), got {self.range_quantiles}")


@dataclass
class BoundTrainConfig(HeadTrainConfig):
    """Training of a :class:`LowerBoundHead` (``pdcmap train-bound``; YAML-loadable):
    :class:`HeadTrainConfig` and

    Attributes
    ----------
    levels : list of float
        Quantile levels (each in (0, 0.5]).
    """

    out: str = "runs/bound/bound.pt"
    levels: list[float] = field(default_factory=lambda: list(LEVELS))

    def __post_init__(self) -> None:
        check_levels(self.levels)
        super().__post_init__()


def load_bound_train_config(path: str | Path) -> BoundTrainConfig:
    """Load a :class:`BoundTrainConfig` from YAML (errors name the file)."""
    return load_yaml(BoundTrainConfig, path)


class StepBatches(torch.utils.data.Sampler):
    """Batch ``s`` (from ``start``) is drawn by ``default_rng([seed, s])``: the same batches
    in the same order whether a run is resumed or not."""

    def __init__(self, n: int, batch_size: int, seed: int, start: int, steps: int):
        self.n, self.batch_size, self.seed, self.start, self.steps = n, batch_size, seed, start, steps

    def __len__(self) -> int:
        return max(0, self.steps - self.start)

    def __iter__(self):
        for step in range(self.start, self.steps):
            rng = np.random.default_rng([self.seed, step])
            yield rng.choice(self.n, size=min(self.batch_size, self.n), replace=False).tolist()


#: Settings that do not change what is learnt: a resumed run may differ in them.
_RUNTIME_SETTINGS = ("progress", "threads", "workers", "save_every")


def _run_settings(settings: dict | None) -> dict | None:
    """``settings`` without :data:`_RUNTIME_SETTINGS` (what a resumed run must match)."""
    return None if not isinstance(settings, dict) else {k: v for k, v in settings.items()
                                                        if k not in _RUNTIME_SETTINGS}


def training_views(config: HeadTrainConfig) -> list:
    """The sequences of :attr:`BoundTrainConfig.train`, each also with a range cut and with
    transplanted holes (hidden pixels scored against the synthetic truth)."""
    seqs = [open_folder(p) for p in find_sequences(config.train)]
    views: list = list(seqs)
    for k, seq in enumerate(seqs):
        q = config.range_quantiles[k % len(config.range_quantiles)]
        views.append(HiddenSequence(seq, HideMode("range", range_cuts(seq, [q])[0]), config.seed + 100 + k,
                                    target="truth"))
        views.append(HiddenSequence(seq, HideMode("transplant"), config.seed + 200 + k, target="truth"))
    return views


@dataclass
class FitResult:
    """What :func:`fit_head` returns: the trained head, the frozen model's checkpoint,
    the steps done, one history row per step (the loss, then the step's statistics)
    and the seconds this run took."""

    head: torch.nn.Module
    checkpoint: Path
    steps: int
    history: list
    seconds: float


def fit_head(config: HeadTrainConfig, make_head, step_loss, what: str, dataset=CompletionDataset,
             resume: bool = False) -> FitResult:
    """Train a head on the frozen model of ``config.checkpoint``, resumably.

    Parameters
    ----------
    config : HeadTrainConfig
    make_head : callable
        ``make_head(completion_net) -> nn.Module``, the untrained head.
    step_loss : callable
        ``step_loss(module, head, batch) -> (loss, [statistics...])``, or None for a
        batch with nothing to learn from (the step still counts).
    what : str
        Names the head in the progress bar and in errors ("lower-bound head").
    dataset : type
        The :class:`~pdcmap.completion.dataset.CompletionDataset` (sub)class of the views.

    Raises
    ------
    ConfigError, DataError, CheckpointError
        Bad settings, sequences without ground truth, a bad checkpoint or resume state.
    """
    checkpoint = Path(config.checkpoint) if config.checkpoint else DEFAULT_MODEL
    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    pipe = CompletionPipeline.from_checkpoint(checkpoint, calibrated=False, channels_last=False)
    module = pipe.module.eval()
    for p in module.parameters():
        p.requires_grad_(False)
    head = make_head(module.completion)
    optimiser = torch.optim.Adam(head.parameters(), lr=config.lr)
    out = Path(config.out)
    last = out.with_name(out.name + ".last.pt")
    start, history = 0, []
    if resume and last.is_file():
        state = read_torch_file(last, f"{what} training state")
        if not isinstance(state, dict) or _run_settings(state.get("settings")) != _run_settings(to_dict(config)):
            raise CheckpointError(last, "holds a run with other settings; start afresh without --resume or "
                                        "use the same configuration")
        head.load_state_dict(state["weights"])
        optimiser.load_state_dict(state["optimiser"])
        start, history = int(state["step"]), list(state["history"])
    data = dataset(training_views(config), pipe.config.image_width, tuple(config.crop), augment=True,
                   max_frames=config.max_samples)
    loader = torch.utils.data.DataLoader(
        data, batch_sampler=StepBatches(len(data), config.batch_size, config.seed, start, config.steps),
        num_workers=config.workers)
    bar = tqdm(total=config.steps, initial=start, desc=what, disable=not config.progress, unit="step")
    t0, step = time.time(), start
    for batch in loader:
        step += 1
        result = step_loss(module, head, batch)  # the frozen networks build no graph
        if result is not None:
            loss, stats = result
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            history.append([float(loss.detach()), *stats])
            bar.set_postfix(loss=f"{np.mean([h[0] for h in history[-25:]]):.4f}")
        bar.update(1)
        if step % config.save_every == 0 or step == config.steps:
            save_checkpoint(last, {"settings": to_dict(config), "step": step, "history": history,
                                   "weights": head.state_dict(), "optimiser": optimiser.state_dict()})
    bar.close()
    return FitResult(head, checkpoint, step, history, round(time.time() - t0, 1))


def train_lower_bound(config: BoundTrainConfig | None = None, resume: bool = False) -> Path:
    """Train a :class:`LowerBoundHead` on the frozen model of ``config.checkpoint``.

    Returns
    -------
    Path
        ``config.out``; its metadata holds the settings and, over the last 100 steps,
        the share of training hole pixels at or above each bound.

    Raises
    ------
    ConfigError, DataError, CheckpointError
        Bad settings, sequences without ground truth, a bad checkpoint or resume state.
    """
    config = config or BoundTrainConfig()
    levels = torch.tensor(check_levels(config.levels)).view(1, -1, 1, 1)

    def step_loss(module, head, batch):
        rgb, depth, truth = batch["rgb"], batch["depth"], batch["depth_gt"]
        holes = (depth <= 0) & (truth > 0)
        if not holes.any():
            return None
        z, _, b = network_outputs(module, head, rgb, depth)
        r_true = torch.log(truth.clamp_min(_MIN_DEPTH))
        log_lower = torch.log(z.clamp_min(_MIN_DEPTH)) - b
        loss = pinball_loss(r_true, log_lower, levels)[holes.expand_as(b)].mean()
        with torch.no_grad():
            above = [(r_true >= log_lower[:, k:k + 1])[holes].float().mean().item() for k in range(b.shape[1])]
        return loss, above

    fit = fit_head(config, lambda net: LowerBoundHead(net, config.levels), step_loss, "lower-bound head",
                   resume=resume)
    n = len(fit.head.levels)
    recent = np.asarray(fit.history[-100:], np.float64) if fit.history else np.zeros((0, 1 + n))
    metadata = {"trained": {"settings": to_dict(config), "checkpoint": str(fit.checkpoint), "steps": fit.steps,
                            "seconds": fit.seconds,
                            "loss_last_100": float(recent[:, 0].mean()) if len(recent) else None,
                            "share_above_bound_last_100": {str(q): float(recent[:, 1 + k].mean())
                                                           for k, q in enumerate(fit.head.levels)} if len(recent) else {}}}
    return save_bound(config.out, fit.head, fit.checkpoint, metadata)
