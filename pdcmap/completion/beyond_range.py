"""A beyond-range classifier: which hole pixels look past the sensor's range.

A hole pixel whose surface lies beyond the sensor's maximum range (6 m for the synthetic
sensor, about 4-10 m for a Kinect) is empty at least up to that range, whatever depth
the completion gives it: the fusion can carve it that far as a physical floor
(:mod:`pdcmap.evaluation.fusion`, ``range_floor``). The completion's own depth does not
say which pixels these are (dark objects in front of far walls are completed beyond
range too; README, "Where the free space RC leaves lies"), so a classifier is learnt
for it: a :class:`BeyondRangeHead`, a copy of the network's sigma decoder on the same
frozen encoder features (:mod:`pdcmap.completion.heads`), predicting the probability
that a hole pixel's true depth lies beyond the range of its view. It is trained with
the binary cross-entropy on hole pixels with ground truth
(:func:`pdcmap.completion.train_beyond_range.train_beyond_range`, ``pdcmap
train-range``) on the views the lower-bound head learns from: the sensor's own holes
(the range is the sensor's, from the sequence's ``meta.yaml``), range cuts at the
sequence's own depth quantiles (the range is the cut) and transplanted holes.

What it cannot tell is a surface *nearer* than the sensor's minimum range: it reads as a
hole and looks like the room behind it (a door frame at 0.4 m next to a corridor), so
the fusion only trusts it where the map has already seen the first metre of the ray
empty (see :func:`pdcmap.evaluation.fusion.range_floor`).

>>> pipe = CompletionPipeline.from_checkpoint(None, beyond_range="default")  # doctest: +SKIP
>>> p = pipe.beyond_range_probability(rgb, raw_depth)  # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn

from pdcmap.completion.heads import load_weights, read_head, save_head, sigma_decoder_copy
from pdcmap.completion.model_files import DEFAULT_BEYOND_RANGE, beyond_range_file  # noqa: F401 (re-exported)
from pdcmap.completion.networks import CompletionNet

FORMAT = "pdcmap-beyond-range"
VERSION = 1


class BeyondRangeHead(nn.Module):
    """``p = sigmoid(head(features))``: the probability that a hole pixel's surface lies
    beyond its view's range (module docstring). Starts at p = 0.5 everywhere."""

    def __init__(self, completion: CompletionNet):
        super().__init__()
        self.decoder = sigma_decoder_copy(completion, 1, "beyond-range head")

    def logits(self, features: tuple[torch.Tensor, ...], guide: torch.Tensor) -> torch.Tensor:
        """The logit ``(B, 1, H, W)`` (what the training loss takes)."""
        return self.decoder(*features, guide).float()

    def forward(self, features: tuple[torch.Tensor, ...], guide: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(features, guide))


def beyond_range_labels(depth_gt: torch.Tensor, range_m: torch.Tensor | float) -> torch.Tensor:
    """1 where the true depth (m) lies beyond ``range_m`` (m; broadcasts, e.g. one range
    per sample ``(B, 1, 1, 1)``), else 0 (float)."""
    return (depth_gt > range_m).float()


def save_beyond_range(path: str | Path, head: BeyondRangeHead, checkpoint: str | Path,
                      metadata: dict | None = None) -> Path:
    """Write a classifier (weights, the SHA-256 of its checkpoint) atomically."""
    return save_head(path, FORMAT, VERSION, head, checkpoint, metadata=metadata)


def load_beyond_range(path: str | Path, completion: CompletionNet, checkpoint: str | Path | None = None
                      ) -> tuple[BeyondRangeHead, dict]:
    """Read a classifier written by :func:`save_beyond_range` for ``completion``'s architecture.

    Parameters
    ----------
    path : str or Path
        The file; ``"default"`` is :data:`DEFAULT_BEYOND_RANGE`.
    completion : CompletionNet
        The network it was trained on.
    checkpoint : str or Path, optional
        That network's checkpoint file: refused unless its SHA-256 is the recorded one.

    Raises
    ------
    CheckpointError
        Missing, truncated or foreign file, weights of another architecture, or a
        classifier trained for another checkpoint.
    """
    path = beyond_range_file(path)
    content = read_head(path, FORMAT, VERSION, "beyond-range classifier", "pdcmap train-range", checkpoint)
    head = BeyondRangeHead(completion)
    return load_weights(head, content, path), dict(content.get("metadata") or {})
