"""Adapt a completion model to a real sequence by hiding its own depth (no labels).

A real sequence has no ground truth, but its raw depth is real. Hiding some of it
(:mod:`pdcmap.data.hide`) and training the network to bring it back teaches the model
this camera's holes and this environment's far surfaces, which the synthetic training
generator knows only in its own style. It is the self-supervised fine-tuning of issue 12:
start from a trained model (the shipped one by default), train its completion network
(the normal and boundary networks stay frozen) on the frames given, and score it on other
frames of the sequence (``pdcmap evaluate-real --frames A:B``), never on the frames it
was adapted on.

Training samples are the frames with one hide mode each, in equal shares of two kinds:

- **range cuts**: everything beyond a cut hidden, with the cuts at quantiles of the
  sequence's own measured depth (:func:`range_cuts`), so that they scale with the scene
  and not with a number in metres tuned on one room;
- **other holes**: holes transplanted from other frames (real hole shapes on surfaces of
  every depth), blobs and edge bands.

Each mode's masks are drawn from its own seed, so every sample is reproducible, and a
mode listed twice (``transplant`` with two seeds) gives different donors.

Hidden depth teaches nothing about the pixels the sensor itself left empty: their depth
is unknown, and it is there that the truth often lies beyond the sensor's range. Left
alone the model drifts on them towards what the hidden pixels taught (depth just past
the cut, a small sigma). With ``teacher_weight`` > 0 the starting model's depth and
sigma on those pixels, computed once on the full raw frames, are a second target
(:func:`pdcmap.completion.loss.teacher_loss`): learning without forgetting.

With ``calibrate`` the adapted network's sigma is then calibrated
(:mod:`pdcmap.completion.calibration`) on the same frames with every mode's masks drawn
again from other seeds, and the calibration is stored in the model's metadata. It is off
by default: hidden depth lies within the sensor's range, and a calibration fitted there
makes the sigma of the sensor's own range holes far too small (office 3000008: 65 -> 45 %
of its range holes within one sigma; README, "Adapting the network to a real sequence").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pdcmap.completion.checkpoint import load_checkpoint
from pdcmap.completion.config import TrainConfig
from pdcmap.completion.dataset import CompletionDataset
from pdcmap.completion.inputs import depth_to_tensor, resize_nearest
from pdcmap.completion.pipeline import DEFAULT_MODEL
from pdcmap.config import from_dict, load_yaml, to_dict
from pdcmap.data.frame import Sequence
from pdcmap.data.hide import HIDE_KINDS, HiddenSequence, HideMode, measured
from pdcmap.errors import ConfigError, DataError

#: Hide modes of the "other holes" half (range cuts are the other half).
OTHER_MODES: tuple[str, ...] = ("transplant", "blobs", "edges")


@dataclass
class AdaptConfig:
    """Settings of :func:`adapt_to_sequence`.

    Attributes
    ----------
    out_dir : str
        Run folder (``model.pt``, ``best.pt``, ``last.pt``, ``log.csv``, ``config.yaml``).
    checkpoint : str
        Model to start from ("" = the shipped ``pdcmap/models/default.pt``).
    range_quantiles : list of float
        Range cuts at these quantiles of the measured depth (in (0, 1)).
    other_modes : list of str
        Hide modes of the other-holes half (``transplant``, ``blobs``, ``edges``,
        ``grazing``); they are cycled until the half has as many modes as there are
        range cuts, each repeat with a fresh seed.
    epochs : int
        Passes over all samples (frames x modes).
    max_samples : int
        Use at most this many samples, spread evenly over the frames and modes (0 = all):
        a long sequence then costs no more steps per epoch than a short one.
    lr : float
        Peak learning rate (Adam, cosine decay after ``warmup_steps``).
    warmup_steps : int
    size : list of int
        Training crop ``[height, width]`` (pixels at the model's image width; multiples of
        the model's padding multiple).
    batch_size : int
    val_frames : int
        Frames (of the adapted ones, with other masks) that pick the best epoch; 0 = keep
        the last epoch.
    seed : int
        Seed of the masks, crops and training.
    teacher_weight : float
        Weight of the starting model's depth and sigma on the sensor's own holes (module
        doc; 0 = off).
    calibrate : bool
        Fit the sigma calibration after training on the hidden depth and store it in the
        model (module doc: off by default, for a reason).
    calibration_frames : int
        Frames of each mode used for the calibration (spread evenly over the sequence).
    calibration_dist_bins : list of float
        Hole regimes of the calibration by distance to the nearest measurement (image
        widths; :func:`~pdcmap.completion.calibration.regime_index`); empty: one regime.
    device, amp, threads
        As in :class:`~pdcmap.completion.config.TrainConfig`.
    """

    out_dir: str = "runs/adapt"
    checkpoint: str = ""
    range_quantiles: list[float] = field(default_factory=lambda: [0.3, 0.55, 0.8])
    other_modes: list[str] = field(default_factory=lambda: list(OTHER_MODES))
    epochs: int = 3
    max_samples: int = 0
    lr: float = 3e-4
    warmup_steps: int = 10
    size: list[int] = field(default_factory=lambda: [128, 160])
    batch_size: int = 4
    val_frames: int = 16
    seed: int = 0
    teacher_weight: float = 1.0
    calibrate: bool = False
    calibration_frames: int = 28
    calibration_dist_bins: list[float] = field(default_factory=lambda: [0.01, 0.03, 0.08])
    device: str = "auto"
    amp: str = "auto"
    threads: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        if not self.range_quantiles or not all(0.0 < q < 1.0 for q in self.range_quantiles):
            raise ConfigError(f"range_quantiles must be numbers in (0, 1), got {self.range_quantiles}")
        bad = [m for m in self.other_modes if m not in HIDE_KINDS or m == "range"]
        if not self.other_modes or bad:
            raise ConfigError(f"other_modes must be among {[k for k in HIDE_KINDS if k != 'range']}, "
                              f"got {self.other_modes}")
        if min(self.epochs, self.batch_size, self.calibration_frames) < 1 or min(
                self.val_frames, self.warmup_steps, self.max_samples) < 0:
            raise ConfigError("epochs, batch_size and calibration_frames must be >= 1, val_frames, "
                              "warmup_steps and max_samples >= 0")
        if not self.lr > 0:
            raise ConfigError(f"lr must be positive, got {self.lr}")
        if not self.teacher_weight >= 0:
            raise ConfigError(f"teacher_weight must be >= 0, got {self.teacher_weight}")
        if len(self.size) != 2 or min(self.size) < 16:
            raise ConfigError(f"size must be [height, width] >= 16, got {self.size}")


def load_adapt_config(path: str | Path) -> AdaptConfig:
    """Load an :class:`AdaptConfig` from YAML (errors name the file)."""
    return load_yaml(AdaptConfig, path)


def range_cuts(sequence: Sequence, quantiles: list[float], max_frames: int = 24) -> list[float]:
    """Range cuts (m) at ``quantiles`` of the measured depth of up to ``max_frames``
    frames spread over ``sequence``, rounded to centimetres and distinct.

    Raises
    ------
    DataError
        The frames hold no measured depth.
    """
    n = len(sequence)
    idx = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    values = [f.depth[measured(f.depth)] for f in (sequence[int(i)] for i in idx)]
    depth = np.concatenate(values) if values else np.zeros(0, np.float32)
    if depth.size == 0:
        raise DataError(sequence.location, "holds no measured depth to hide (every depth pixel is 0 or invalid)")
    cuts = sorted({round(float(np.quantile(depth, q)), 2) for q in quantiles})
    return [c for c in cuts if c > 0]


def hide_plan(sequence: Sequence, config: AdaptConfig) -> list[tuple[HideMode, int]]:
    """The ``(mode, seed)`` of each copy of the frames: the range cuts, then as many
    other-hole modes (cycled, a new seed per repeat)."""
    seed = config.seed
    plan = [(HideMode("range", c), seed + i) for i, c in enumerate(range_cuts(sequence, config.range_quantiles))]
    for k in range(len(plan)):
        name = config.other_modes[k % len(config.other_modes)]
        plan.append((HideMode(name), seed + 100 + k))
    return plan


def _train_config(config: AdaptConfig, start: dict[str, Any]) -> TrainConfig:
    """The :class:`TrainConfig` of the run: the starting model's, with the completion
    stage replaced and the auxiliary networks taken from the starting model."""
    values = dict(start["train_config"] or {})
    if "model" not in values:
        values["model"] = start["model_config"]
    checkpoint = str(start["path"])
    stage = {**values.get("completion", {}), "epochs": config.epochs, "lr": config.lr,
             "warmup_steps": config.warmup_steps, "size": list(config.size)}
    values.update(
        out_dir=config.out_dir, seed=config.seed, init_from=checkpoint, aux_from="",
        data={"size": list(config.size), "augment": True}, batch_size=config.batch_size,
        device=config.device, amp=config.amp, threads=config.threads, tensorboard=False,
        progress=config.progress, checkpoint_every=50, log_every=10, select_metric="hole_rmse",
        loss={**values.get("loss", {}), "lambda_teacher": config.teacher_weight},
        aux={**values.get("aux", {}), "epochs": 0}, completion=stage,
        finetune={**values.get("finetune", {}), "epochs": 0},
    )
    if values["model"].get("variant") == "frozen":
        raise ConfigError(f"{checkpoint}: a model of the 'frozen' variant cannot be adapted (its depth decoder "
                          "is frozen); adapt a two-decoder model")
    return from_dict(TrainConfig, values, where=f"adapting {checkpoint}")


def adapt_to_sequence(sequence: Sequence, config: AdaptConfig | None = None, resume: bool = False) -> Path:
    """Fine-tune a completion model on ``sequence``'s own depth, hidden (module doc).

    Parameters
    ----------
    sequence : Sequence
        Frames to adapt on (a real sequence, or a view of some of its frames,
        :meth:`~pdcmap.data.frame.Sequence.between`); any ground truth is ignored.
    config : AdaptConfig, optional
    resume : bool
        Continue the run in ``config.out_dir`` from its ``last.pt``.

    Returns
    -------
    Path
        The adapted model (``out_dir/model.pt``); its metadata names the sequence, the
        frames and the hide plan.

    Raises
    ------
    DataError, ConfigError, CheckpointError
        Too few frames, no measured depth, a bad checkpoint or settings.
    """
    from pdcmap.completion.train import Trainer

    config = config or AdaptConfig()
    if len(sequence) < 2:
        raise DataError(sequence.location, f"has {len(sequence)} frame(s); adapting needs at least two "
                                           "(transplanted holes come from another frame)")
    start = load_checkpoint(config.checkpoint or DEFAULT_MODEL, kind="model")
    train_config = _train_config(config, start)
    width = train_config.model.image_width
    plan = hide_plan(sequence, config)
    hidden = [HiddenSequence(sequence, mode, seed) for mode, seed in plan]
    if config.teacher_weight > 0:
        labels = teacher_labels(sequence, start["path"], config)
        train = TeacherDataset(hidden, labels, width, tuple(config.size), augment=True,
                               max_frames=config.max_samples)
    else:
        train = CompletionDataset(hidden, width, tuple(config.size), augment=True, max_frames=config.max_samples)
    val = None
    if config.val_frames:
        # the same frames with masks of other seeds: picks the epoch, says nothing of other frames
        n_cuts = len(plan) // 2
        checks = [HiddenSequence(sequence, plan[(n_cuts - 1) // 2][0], config.seed + 1000),
                  HiddenSequence(sequence, plan[n_cuts][0], config.seed + 1001)]
        val = CompletionDataset(checks, width, None, augment=False, max_frames=config.val_frames)
    metadata = {"adapted": {"sequence": str(sequence.location), "frames": _frames(sequence),
                            "hide": [[mode.name, seed] for mode, seed in plan],
                            "from": str(start["path"]), "settings": to_dict(config)}}
    model = Trainer(train_config, resume=resume, train_data=train, val_data=val, metadata=metadata).run()
    if config.calibrate:
        calibrate_adapted(model, sequence, plan, config)
    return model


def calibrate_adapted(model: Path, sequence: Sequence, plan: list[tuple[HideMode, int]],
                      config: AdaptConfig) -> dict[str, float]:
    """Fit the sigma calibration of the adapted ``model`` on ``sequence`` with the masks of
    ``plan``'s modes drawn again (other seeds), and store it in the model's metadata.

    Returns
    -------
    dict
        Hole-pixel coverage on the calibration frames before and after
        (:func:`~pdcmap.completion.calibration.hole_coverage`).
    """
    from pdcmap.completion.calibration import calibrate_method, file_sha256
    from pdcmap.completion.checkpoint import save_with_metadata
    from pdcmap.completion.pipeline import CompletionPipeline

    pipe = CompletionPipeline.from_checkpoint(model, device=_device(config), calibrated=False)
    checks = [HiddenSequence(sequence, mode, config.seed + 2000 + k) for k, (mode, _) in enumerate(plan)]
    info = {"fitted_on": f"{sequence.location} frames {_frames(sequence)}, hidden again: "
                         + ", ".join(m.name for m, _ in plan),
            "checkpoint_sha256": file_sha256(model)}
    bins = {"dist": tuple(config.calibration_dist_bins)} if config.calibration_dist_bins else {}
    stride = max(1, -(-len(sequence) // config.calibration_frames))
    calibration = calibrate_method(pipe, checks, bins=bins, stride=stride, info=info, progress=config.progress)
    save_with_metadata(model, model, {"calibration": calibration.to_dict()})
    return {"before": calibration.info["hole_coverage_before"], "after": calibration.info["hole_coverage_after"]}


def _device(config: AdaptConfig) -> str:
    """Where the starting model runs outside training (the CPU unless a device is named)."""
    return "cpu" if config.device == "auto" else config.device


def _frames(sequence: Sequence) -> list[int]:
    """``[first, stop)`` of a view of a sequence (``[0, len)`` for a whole one)."""
    start = int(getattr(sequence, "start", 0))
    return [start, start + len(sequence)]


def teacher_labels(sequence: Sequence, checkpoint: str | Path, config: AdaptConfig
                   ) -> list[tuple[np.ndarray, np.ndarray]]:
    """The starting model's depth and sigma (its own, uncalibrated) on every frame of
    ``sequence`` as measured, 0 where the frame has a measurement: the teacher targets
    of the sensor's own holes (module doc)."""
    from tqdm.auto import tqdm

    from pdcmap.completion.pipeline import CompletionPipeline

    teacher = CompletionPipeline.from_checkpoint(checkpoint, device=_device(config), calibrated=False)
    labels = []
    for i in tqdm(range(len(sequence)), desc="teacher", unit="frame", disable=not config.progress):
        frame = sequence[i]
        depth, sigma = teacher.complete(frame.rgb, frame.depth)
        own = ~measured(frame.depth) & np.isfinite(depth) & (depth > 0) & np.isfinite(sigma) & (sigma > 0)
        labels.append((np.where(own, depth, 0.0).astype(np.float32), np.where(own, sigma, 0.0).astype(np.float32)))
    return labels


class TeacherDataset(CompletionDataset):
    """:class:`~pdcmap.completion.dataset.CompletionDataset` over hidden views of one
    sequence whose samples also carry ``teacher_depth`` and ``teacher_sigma`` ``(1, H, W)``
    (metres, 0 where there is no teacher target), from ``labels[i]`` for frame ``i``."""

    def __init__(self, sources: list[Sequence], labels: list[tuple[np.ndarray, np.ndarray]], *args, **kwargs):
        super().__init__(sources, *args, **kwargs)
        self.labels = labels

    def sample_tensors(self, index: int, frame) -> dict[str, torch.Tensor]:
        sample = super().sample_tensors(index, frame)
        size_hw = tuple(sample["rgb"].shape[-2:])
        for name, values in zip(("teacher_depth", "teacher_sigma"), self.labels[self.items[index][1]]):
            sample[name] = resize_nearest(depth_to_tensor(values), size_hw)[0]
        return sample


def describe_plan(sequence: Sequence, config: AdaptConfig) -> str:
    """One line naming the hide modes (for logs)."""
    plan = hide_plan(sequence, config)
    return f"{len(sequence)} frames x {len(plan)} hide modes: " + ", ".join(m.name for m, _ in plan)


__all__ = ["AdaptConfig", "OTHER_MODES", "TeacherDataset", "adapt_to_sequence", "calibrate_adapted", "describe_plan",
           "hide_plan", "load_adapt_config", "range_cuts", "teacher_labels"]
