"""Training of the beyond-range classifier (:mod:`pdcmap.completion.beyond_range`):
``pdcmap train-range``.

A :class:`~pdcmap.completion.beyond_range.BeyondRangeHead` learns on a frozen completion
model from the views the lower-bound head learns from
(:func:`pdcmap.completion.train_bound.training_views`: the sensor's own holes, a range
cut at the sequence's own depth quantiles, transplanted holes), with the label "the true
depth lies beyond this view's range": the cut for a range-cut view, the sensor's range
for the others (``degradation.max_range`` of the sequence's ``meta.yaml``, else
``sensor_range_m``). Batches are a function of the seed and the step, so a resumed run
continues the same sequence of batches.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from pdcmap.completion.beyond_range import BeyondRangeHead, beyond_range_labels, save_beyond_range
from pdcmap.completion.dataset import CompletionDataset
from pdcmap.completion.train_bound import HeadTrainConfig, fit_head
from pdcmap.config import load_yaml, to_dict
from pdcmap.data.frame import Frame, Sequence
from pdcmap.data.hide import HiddenSequence
from pdcmap.errors import ConfigError


@dataclass
class BeyondRangeTrainConfig(HeadTrainConfig):
    """Training of a :class:`BeyondRangeHead` (``pdcmap train-range``; YAML-loadable):
    :class:`~pdcmap.completion.train_bound.HeadTrainConfig` and

    Attributes
    ----------
    sensor_range_m : float
        The sensor's maximum range (m) for sequences whose ``meta.yaml`` does not give
        one (the synthetic generator's is 6 m).
    """

    out: str = "runs/beyond_range/beyond_range.pt"
    steps: int = 600
    sensor_range_m: float = 6.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.sensor_range_m) and self.sensor_range_m > 0):
            raise ConfigError(f"sensor_range_m must be positive, got {self.sensor_range_m}")


def load_beyond_range_train_config(path: str | Path) -> BeyondRangeTrainConfig:
    """Load a :class:`BeyondRangeTrainConfig` from YAML (errors name the file)."""
    return load_yaml(BeyondRangeTrainConfig, path)


def sensor_range(sequence: Sequence, default_m: float) -> float:
    """The maximum range (m) of the sensor that made ``sequence``: its ``meta.yaml``'s
    ``config.degradation.max_range`` where it has one, else ``default_m``."""
    meta = getattr(sequence, "meta", None)
    try:
        value = float(meta["config"]["degradation"]["max_range"])  # type: ignore[index]
    except (TypeError, KeyError, ValueError):
        return float(default_m)
    return value if np.isfinite(value) and value > 0 else float(default_m)


def view_range(view: Sequence, default_m: float) -> float:
    """The range (m) of a training view: a range cut's distance (or the sensor's range,
    if shorter), else the sensor's range (:func:`sensor_range`)."""
    if isinstance(view, HiddenSequence):
        sensor = sensor_range(view.base, default_m)
        return min(float(view.mode.range_m), sensor) if view.mode.is_range else sensor
    return sensor_range(view, default_m)


class RangeViews(CompletionDataset):
    """The training views, each sample with ``range_m``: its view's range (m, one value
    per pixel so that it is cropped with the rest)."""

    def __init__(self, *args, sensor_range_m: float = 6.0, **kwargs):
        super().__init__(*args, **kwargs)
        self.ranges = [view_range(seq, sensor_range_m) for seq in self.sequences]

    def sample_tensors(self, index: int, frame: Frame) -> dict[str, torch.Tensor]:
        t = super().sample_tensors(index, frame)
        t["range_m"] = torch.full_like(t["depth"], self.ranges[self.items[index][0]])
        return t


def train_beyond_range(config: BeyondRangeTrainConfig | None = None, resume: bool = False) -> Path:
    """Train a :class:`BeyondRangeHead` on the frozen model of ``config.checkpoint``.

    Returns
    -------
    Path
        ``config.out``; its metadata holds the settings and, over the last 100 steps,
        the loss, the accuracy at p = 0.5 and the share of hole pixels beyond range.

    Raises
    ------
    ConfigError, DataError, CheckpointError
        Bad settings, sequences without ground truth, a bad checkpoint or resume state.
    """
    config = config or BeyondRangeTrainConfig()

    def step_loss(module, head, batch):
        rgb, depth, truth = batch["rgb"], batch["depth"], batch["depth_gt"]
        holes = (depth <= 0) & (truth > 0)
        if not holes.any():
            return None
        features, guide, _ = module.completion.encode(module.completion_inputs(rgb, depth))
        logits = head.logits(features, guide)
        label = beyond_range_labels(truth, batch["range_m"])
        loss = F.binary_cross_entropy_with_logits(logits[holes], label[holes])
        with torch.no_grad():
            accuracy = ((logits[holes] > 0).float() == label[holes]).float().mean().item()
        return loss, [accuracy, label[holes].mean().item()]

    def views(*args, **kwargs):
        return RangeViews(*args, sensor_range_m=config.sensor_range_m, **kwargs)

    fit = fit_head(config, BeyondRangeHead, step_loss, "beyond-range classifier", dataset=views, resume=resume)
    recent = np.asarray(fit.history[-100:], np.float64) if fit.history else np.zeros((0, 3))
    summary = ({"loss_last_100": float(recent[:, 0].mean()), "accuracy_last_100": float(recent[:, 1].mean()),
                "beyond_share_last_100": float(recent[:, 2].mean())} if len(recent) else {})
    metadata = {"trained": {"settings": to_dict(config), "checkpoint": str(fit.checkpoint), "steps": fit.steps,
                            "seconds": fit.seconds, **summary}}
    return save_beyond_range(config.out, fit.head, fit.checkpoint, metadata)
