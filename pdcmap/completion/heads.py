"""Heads on the frozen completion network: what the learned lower bound
(:mod:`pdcmap.completion.bound`) and the beyond-range classifier
(:mod:`pdcmap.completion.beyond_range`) share.

A head is a copy of the network's sigma decoder (it already tells confident pixels from
doubtful ones) with a new output layer, reading the completion encoder's features; the
network itself is untouched. Its file holds the weights, a format tag, and the SHA-256
of the checkpoint it was trained on, so that it is never run on another network.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from pdcmap.completion.calibration import file_sha256
from pdcmap.completion.checkpoint import base_metadata, check_format, plain, read_torch_file, save_checkpoint
from pdcmap.completion.networks import CompletionNet
from pdcmap.errors import CheckpointError, ConfigError


def sigma_decoder_copy(completion: CompletionNet, out_channels: int, what: str) -> nn.Module:
    """A trainable copy of ``completion``'s sigma decoder with a new ``out_channels``
    output layer (zero weights and bias: the caller sets the bias).

    Raises
    ------
    ConfigError
        For the shared-decoder variant, which has no sigma decoder.
    """
    if completion.shared:
        raise ConfigError(f"a {what} needs a two-decoder model (the shared-decoder variant has no "
                          "sigma decoder to start from)")
    decoder = copy.deepcopy(completion.sigma_decoder)
    old = decoder.out
    decoder.out = nn.Conv2d(old.in_channels, int(out_channels), 3, padding=1)
    nn.init.zeros_(decoder.out.weight)
    nn.init.zeros_(decoder.out.bias)
    decoder.requires_grad_(True)  # the copy of a frozen network's decoder would be frozen too
    return decoder


def network_outputs(module: nn.Module, head: nn.Module, rgb: torch.Tensor, depth: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Depth, sigma and ``head``'s output ``(B, C, H, W)`` at model resolution.

    ``module`` is a :class:`~pdcmap.completion.pipeline.PipelineModule`; its networks run
    once, the head reads the completion encoder's features.
    """
    features, guide, filled = module.completion.encode(module.completion_inputs(rgb, depth))
    depth, sigma = module.completion.decode(features, guide, filled)
    return depth.float().clamp_min(0.0), sigma.float(), head(features, guide)


def head_output(module: nn.Module, head: nn.Module, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """``head``'s output ``(B, C, H, W)`` alone at model resolution: the auxiliary networks
    and the completion encoder run, the depth and sigma decoders do not."""
    features, guide, _ = module.completion.encode(module.completion_inputs(rgb, depth))
    return head(features, guide)


def save_head(path: str | Path, fmt: str, version: int, head: nn.Module, checkpoint: str | Path,
              fields: dict[str, Any] | None = None, metadata: dict | None = None) -> Path:
    """Write a head (weights, ``fields``, the SHA-256 of its checkpoint) atomically."""
    content = {"format": fmt, "version": version, **(fields or {}),
               "checkpoint_sha256": file_sha256(checkpoint),
               "weights": {k: v.detach().to("cpu", copy=True) for k, v in head.state_dict().items()},
               "metadata": plain({**base_metadata(), **(metadata or {})})}
    return save_checkpoint(Path(path), content)


def read_head(path: Path, fmt: str, version: int, what: str, command: str,
              checkpoint: str | Path | None = None) -> dict:
    """The content of a head file written by :func:`save_head`, checked.

    Parameters
    ----------
    path : Path
    fmt, version : str, int
        The format it must have.
    what : str
        What the file is, for errors ("lower-bound head").
    command : str
        The command that writes one, for errors ("pdcmap train-bound").
    checkpoint : str or Path, optional
        The network's checkpoint file: refused unless its SHA-256 is the recorded one.

    Raises
    ------
    CheckpointError
        Missing, truncated or foreign file, or a head trained for another checkpoint.
    """
    content = read_torch_file(path, what)
    check_format(content, path, fmt, version, what, command)
    if checkpoint is not None:
        sha = file_sha256(checkpoint)
        if content.get("checkpoint_sha256") != sha:
            raise CheckpointError(path, f"was trained for another checkpoint (SHA-256 "
                                        f"{str(content.get('checkpoint_sha256'))[:12]}..., not {checkpoint}'s "
                                        f"{sha[:12]}...); train one with `{command} --checkpoint "
                                        f"{checkpoint}`")
    return content


def load_weights(head: nn.Module, content: dict, path: Path) -> nn.Module:
    """``head`` with the weights of a head file's ``content``, in eval mode.

    Raises
    ------
    CheckpointError
        Weights of another architecture.
    """
    try:
        head.load_state_dict(content.get("weights") or {})
    except RuntimeError as exc:
        raise CheckpointError(path, f"does not fit the model ({str(exc).splitlines()[0]})") from None
    return head.eval()
