"""Building blocks of the completion networks: gated convolutions and a push-pull fill.

A gated convolution (Yu et al. 2019, used by Huang et al. 2019) multiplies a feature
convolution's activation by a learned soft mask, ``LeakyReLU_0.2(W_f * x) *
sigmoid(W_g * x)``, which lets every layer learn where its input is trustworthy; that
matters for inputs with holes.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils import parametrizations, parametrize


class GatedConv2d(nn.Module):
    """Gated convolution: ``LeakyReLU(feature(x), 0.2) * sigmoid(gate(x))``.

    The feature and gating convolutions are stored as one convolution with
    ``2 * out_channels`` outputs (the same arithmetic as two parallel convolutions, in
    one kernel call); with ``spectral_norm`` the stacked weight is spectrally
    normalised (one power iteration per training step).

    Parameters
    ----------
    in_channels, out_channels : int
    kernel_size : int
    stride : int
    dilation : int
        Padding is ``dilation * (kernel_size - 1) // 2``, so stride 1 keeps the size
        and stride 2 halves it (rounding up).
    spectral_norm : bool
    activation : bool
        Apply the LeakyReLU to the feature branch (False: a linear gated output).

    Shapes
    ------
    ``(B, in_channels, H, W) -> (B, out_channels, ceil(H / stride), ceil(W / stride))``
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        stride: int = 1,
        dilation: int = 1,
        spectral_norm: bool = False,
        activation: bool = True,
    ):
        super().__init__()
        self.out_channels = out_channels
        self.activation = activation
        padding = dilation * (kernel_size - 1) // 2
        conv = nn.Conv2d(in_channels, 2 * out_channels, kernel_size, stride=stride,
                         padding=padding, dilation=dilation)
        self.conv = parametrizations.spectral_norm(conv) if spectral_norm else conv

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feature, gate = torch.split(self.conv(x), self.out_channels, dim=1)
        if self.activation:
            feature = F.leaky_relu(feature, 0.2)
        return feature * torch.sigmoid(gate)


def remove_spectral_norm(module: nn.Module) -> nn.Module:
    """Bake spectrally normalised weights into plain ones (for fast inference / export).

    The result computes exactly what ``module.eval()`` computed (the stored power
    iteration vectors fix the normalisation), without the per-call normalisation.
    Works in place and returns ``module``.
    """
    for sub in module.modules():
        if parametrize.is_parametrized(sub, "weight"):
            parametrize.remove_parametrizations(sub, "weight", leave_parametrized=True)
    return module


def conv_block(in_channels: int, out_channels: int) -> nn.Sequential:
    """Two 3x3 convolutions with LeakyReLU(0.2), the unit of the small U-Nets."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, padding=1),
        nn.LeakyReLU(0.2, inplace=True),
        nn.Conv2d(out_channels, out_channels, 3, padding=1),
        nn.LeakyReLU(0.2, inplace=True),
    )


def upsample_to(x: torch.Tensor, size: tuple[int, int] | torch.Size) -> torch.Tensor:
    """Nearest-neighbour upsampling of ``x`` to spatial ``size``."""
    return F.interpolate(x, size=size, mode="nearest")


def push_pull_levels(height: int, width: int) -> int:
    """Pyramid levels that bring a ``height`` x ``width`` image down to one pixel."""
    return max(1, math.ceil(math.log2(max(height, width, 2))))


def push_pull_fill(depth: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Fill invalid depth by a push-pull (pyramid) interpolation of the valid pixels.

    Pull: a pyramid of 2x2 means of ``depth * valid`` and ``valid``; each level's value
    is their ratio where any pixel of its footprint is valid. Push: from the coarsest
    level down, pixels with no valid data at a level take the bilinearly upsampled
    value of the level above. Valid pixels keep their depth.

    Parameters
    ----------
    depth : Tensor, (B, 1, H, W)
        Depth (any unit); values at invalid pixels are ignored.
    valid : Tensor, (B, 1, H, W)
        1 where ``depth`` is valid, else 0.

    Returns
    -------
    filled : Tensor, (B, 1, H, W)
        Depth everywhere (0 only where the whole image is invalid).
    level : Tensor, (B, 1, H, W)
        Pyramid level each pixel's value came from, divided by the number of levels:
        0 for valid pixels, growing with the distance to the nearest valid pixel.
    """
    valid = valid.to(depth.dtype)
    n_levels = push_pull_levels(depth.shape[-2], depth.shape[-1])
    sums = [depth * valid]
    weights = [valid]
    for _ in range(n_levels):
        sums.append(F.avg_pool2d(sums[-1], 2, ceil_mode=True))
        weights.append(F.avg_pool2d(weights[-1], 2, ceil_mode=True))
    filled = sums[-1] / weights[-1].clamp_min(1e-12)
    level = torch.full_like(filled, float(n_levels))
    for lvl in range(n_levels - 1, -1, -1):
        size = sums[lvl].shape[-2:]
        has = weights[lvl] > 0
        value = sums[lvl] / weights[lvl].clamp_min(1e-12)
        up = F.interpolate(filled, size=size, mode="bilinear", align_corners=False)
        up_level = F.interpolate(level, size=size, mode="nearest")
        filled = torch.where(has, value, up)
        level = torch.where(has, torch.full_like(up_level, float(lvl)), up_level)
    return filled, level / n_levels
