"""A learned lower bound of the completed depth: a quantile head on the completion network.

The post-hoc calibration (:mod:`pdcmap.completion.calibration`) scales one error law over
all hole pixels, and that law is set by the worst holes of its fit frames: its 10 % lower
bound lies at 15-18 % of the completed depth on the held-out style and 2-3 % on teddy
(model card, "Calibration"), true but useless. Whether a completion may overshoot is
visible in the image (a hole on a near object, ringed by a far wall, is where the network
reaches through; a floor running away from the camera is not), so the bound is learnt per
pixel instead: a :class:`LowerBoundHead`, a copy of the network's sigma decoder on the
same frozen encoder features, predicts ``b_k >= 0`` for each level ``q_k`` and

.. math::

    \\text{lower}_k = z \\, e^{-b_k},

trained with the pinball (quantile) loss of the log depth (:func:`pinball_loss`) on hole
pixels with ground truth, so that the true depth lies below ``lower_k`` with probability
``q_k`` on frames like the training ones. Depth and sigma are untouched: the head is a
separate file beside its checkpoint (``pdcmap/models/default.bound.pt`` for the shipped
model), recording the checkpoint's SHA-256.

Training (:func:`pdcmap.completion.train_bound.train_lower_bound`, ``pdcmap
train-bound``) uses synthetic sequences
with every hole kind the real protocol has: the sensor's own holes, a range cut at the
sequence's own depth quantiles and holes transplanted from another frame, each scored
against the synthetic ground truth (:class:`~pdcmap.data.hide.HiddenSequence` with
``target="truth"``). Batches are a function of the seed and the step, so a resumed run
continues the same sequence of batches.

>>> pipe = CompletionPipeline.from_checkpoint(None, lower_bound="default")  # doctest: +SKIP
>>> depth, sigma, bounds = pipe.complete_with_bounds(rgb, raw_depth, (0.1,))  # doctest: +SKIP
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence as TypingSequence

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from pdcmap.completion.heads import load_weights, read_head, save_head, sigma_decoder_copy
from pdcmap.completion.networks import CompletionNet
from pdcmap.errors import CheckpointError, ConfigError

FORMAT = "pdcmap-lower-bound"
VERSION = 1
#: Quantile levels of a head trained with the defaults.
LEVELS: tuple[float, ...] = (0.05, 0.1, 0.2)
#: The shipped model's head.
DEFAULT_BOUND = Path(__file__).resolve().parent.parent / "models" / "default.bound.pt"


def pinball_loss(log_true: torch.Tensor, log_lower: torch.Tensor, q: torch.Tensor | float) -> torch.Tensor:
    """Elementwise pinball (quantile) loss of a lower bound in log depth.

    ``r = log_true - log_lower``; the loss ``max(q r, (q - 1) r)`` is minimised in
    expectation when ``log_lower`` is the ``q`` quantile of ``log_true``, i.e. when the
    true depth lies below the bound with probability ``q``. ``q`` broadcasts (one level
    per channel).
    """
    r = log_true - log_lower
    return torch.maximum(q * r, (q - 1.0) * r)


class LowerBoundHead(nn.Module):
    """``b_k = softplus(head(features))``, one channel per level (module docstring).

    Built from a trained :class:`~pdcmap.completion.networks.CompletionNet`: a copy of its
    sigma decoder (it already tells confident pixels from doubtful ones) with a new
    output layer, zero weights and a bias so that every bound starts at ``z exp(-b0)``.
    """

    def __init__(self, completion: CompletionNet, levels: TypingSequence[float] = LEVELS, b_init: float = 0.4):
        super().__init__()
        self.levels = check_levels(levels)
        self.decoder = sigma_decoder_copy(completion, len(self.levels), "lower-bound head")
        nn.init.constant_(self.decoder.out.bias, math.log(math.expm1(b_init)))

    def forward(self, features: tuple[torch.Tensor, ...], guide: torch.Tensor) -> torch.Tensor:
        return F.softplus(self.decoder(*features, guide).float())


def check_levels(levels: TypingSequence[float]) -> tuple[float, ...]:
    """Levels as a sorted tuple of distinct floats in (0, 0.5]."""
    out = tuple(sorted({float(q) for q in levels}))
    if not out or any(not 0.0 < q <= 0.5 for q in out):
        raise ConfigError(f"lower-bound levels must be in (0, 0.5], got {list(levels)}")
    return out


def lower_bounds(depth: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``depth * exp(-b)`` per level: ``(L, H, W)`` metres from ``(H, W)`` and ``(L, H, W)``."""
    return (np.asarray(depth, np.float32)[None] * np.exp(-np.asarray(b, np.float32))).astype(np.float32)


# --------------------------------------------------------------------------- files


def bound_file(path: str | Path) -> Path:
    """The head file a name stands for: ``"default"`` is :data:`DEFAULT_BOUND`."""
    return DEFAULT_BOUND if str(path).strip().lower() == "default" else Path(path)


def save_bound(path: str | Path, head: LowerBoundHead, checkpoint: str | Path,
               metadata: dict | None = None) -> Path:
    """Write a head (weights, levels, the SHA-256 of its checkpoint) atomically."""
    return save_head(path, FORMAT, VERSION, head, checkpoint, {"levels": list(head.levels)}, metadata)


def load_bound(path: str | Path, completion: CompletionNet, checkpoint: str | Path | None = None
               ) -> tuple[LowerBoundHead, dict]:
    """Read a head written by :func:`save_bound` for ``completion``'s architecture.

    Parameters
    ----------
    path : str or Path
        The head file; ``"default"`` is :data:`DEFAULT_BOUND`.
    completion : CompletionNet
        The network it was trained on (its sigma decoder gives the head's shape).
    checkpoint : str or Path, optional
        That network's checkpoint file: refused unless its SHA-256 is the recorded one.

    Raises
    ------
    CheckpointError
        Missing, truncated or foreign file, weights of another architecture, or a head
        trained for another checkpoint.
    """
    path = bound_file(path)
    content = read_head(path, FORMAT, VERSION, "lower-bound head", "pdcmap train-bound", checkpoint)
    try:
        head = LowerBoundHead(completion, content.get("levels") or ())
    except ConfigError as exc:
        raise CheckpointError(path, f"does not fit the model ({str(exc).splitlines()[0]})") from None
    return load_weights(head, content, path), dict(content.get("metadata") or {})
