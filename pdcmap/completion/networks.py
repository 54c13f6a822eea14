"""The completion networks (DESIGN.md §2.2).

- :class:`NormalNet`: RGB-D -> unit surface normals (camera frame).
- :class:`BoundaryNet`: RGB -> logits of none / occlusion / crease.
- :class:`CompletionNet`: Huang et al.'s gated-convolution encoder-decoder with the
  paper's probabilistic extension (a depth decoder and an uncertainty decoder ending in
  SoftPlus on a shared encoder), or one shared decoder with two output channels.
- :class:`BoundaryConsistencyNet`: a small U-Net mapping predicted depth to an edge map,
  used by the loss only.

All networks take the tensors built by :mod:`pdcmap.completion.inputs` with height and
width multiples of 8 (16 for the pipeline's padding).
"""

from __future__ import annotations

import math

import kornia
import torch
import torch.nn.functional as F
from torch import nn

from pdcmap.completion.config import ModelConfig
from pdcmap.completion.inputs import (
    AUX_CHANNELS,
    COMPLETION_CHANNELS,
    CH_DEPTH,
    CH_MASK,
    RES_LOG_GEOMETRY,
    RES_LOG_NEAREST,
    RESIDUAL_CHANNELS,
)
from pdcmap.completion.layers import GatedConv2d, conv_block, push_pull_fill, upsample_to


class UNet(nn.Module):
    """A compact U-Net: ``levels`` 2x downsamplings, concatenated skips.

    Shapes
    ------
    ``(B, in_channels, H, W) -> (B, out_channels, H, W)``, H and W multiples of
    ``2 ** levels``.
    """

    def __init__(self, in_channels: int, out_channels: int, width: int = 16, levels: int = 3):
        super().__init__()
        widths = [width * 2**i for i in range(levels + 1)]
        self.down = nn.ModuleList([conv_block(in_channels, widths[0])])
        self.down.extend(conv_block(widths[i], widths[i + 1]) for i in range(levels))
        self.up = nn.ModuleList(
            conv_block(widths[i + 1] + widths[i], widths[i]) for i in reversed(range(levels))
        )
        self.head = nn.Conv2d(widths[0], out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for i, block in enumerate(self.down):
            x = block(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        skips.pop()
        for block in self.up:
            skip = skips.pop()
            x = block(torch.cat([upsample_to(x, skip.shape[-2:]), skip], dim=1))
        return self.head(x)


def _with_fill(x: torch.Tensor) -> torch.Tensor:
    """Append the push-pull fill of the depth channel and its level to ``x``."""
    depth = x[:, CH_DEPTH:CH_DEPTH + 1]
    valid = x[:, CH_MASK:CH_MASK + 1]
    filled, level = push_pull_fill(depth, valid)
    return torch.cat([x, filled, level], dim=1)


def depth_slopes(depth: torch.Tensor) -> torch.Tensor:
    """Surface slopes of a (filled) depth image as angles, ``(B, 1, H, W) -> (B, 2, H, W)``.

    ``atan(W * d(log z)/du)`` and ``atan(W * d(log z)/dv)`` (radians, central differences,
    W the image width in pixels). For a pinhole camera whose focal length is about W
    pixels, ``W * dz/du / z`` is the tangent of the surface's tilt away from the image
    plane along u (near the image centre), so the two channels are nearly a linear
    function of the normal: a small network learns normals from them, where from depth
    itself it must learn to divide its gradients by the depth. The arctangent bounds the
    jumps at occluding edges. Scale-free: the depth's unit does not matter.
    """
    log_depth = torch.log(depth.float().clamp_min(1e-4))
    grad = kornia.filters.spatial_gradient(log_depth, mode="diff", order=1, normalized=False)[:, 0]
    return torch.atan(0.5 * depth.shape[-1] * grad)  # 'diff' spans two pixels


def _downsample(x: torch.Tensor, factor: int) -> torch.Tensor:
    return x if factor == 1 else F.avg_pool2d(x, factor)


def _upsample(x: torch.Tensor, size: torch.Size) -> torch.Tensor:
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


class NormalNet(nn.Module):
    """RGB-D -> unit surface normals.

    Input: the auxiliary tensor of :func:`pdcmap.completion.inputs.aux_input`
    ``(B, 5, H, W)`` (RGB in [0, 1], scaled depth, validity mask); a push-pull fill of
    the depth is appended internally. Output ``(B, 3, H, W)`` unit vectors in the camera
    frame. With ``downsample`` > 1 the U-Net runs at ``1 / downsample`` of the input
    resolution (2x2 means in, bilinear upsampling out), which is 4x cheaper at 2. With
    ``depth_slopes`` the surface slopes of the filled depth (:func:`depth_slopes`, two
    channels) are appended too.
    """

    def __init__(self, width: int = 12, downsample: int = 1, depth_slopes: bool = False):
        super().__init__()
        self.downsample = downsample
        self.depth_slopes = depth_slopes
        self.net = UNet(AUX_CHANNELS + 2 + (2 if depth_slopes else 0), 3, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = _with_fill(x)
        if self.depth_slopes:
            x = torch.cat([x, depth_slopes(x[:, AUX_CHANNELS:AUX_CHANNELS + 1])], dim=1)
        out = self.net(_downsample(x, self.downsample))
        return F.normalize(_upsample(out, x.shape[-2:]), dim=1, eps=1e-6)


class BoundaryNet(nn.Module):
    """RGB -> per-pixel logits of none / occlusion / crease, ``(B, 3, H, W)`` (at
    ``1 / downsample`` resolution inside, like :class:`NormalNet`)."""

    def __init__(self, width: int = 12, downsample: int = 1):
        super().__init__()
        self.downsample = downsample
        self.net = UNet(3, 3, width)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return _upsample(self.net(_downsample(rgb, self.downsample)), rgb.shape[-2:])


class BoundaryConsistencyNet(nn.Module):
    """Predicted depth ``(B, 1, H, W)`` (scaled) -> edge map in [0, 1] ``(B, 1, H, W)``."""

    def __init__(self, width: int = 8):
        super().__init__()
        self.net = UNet(1, 1, width, levels=2)

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(depth))


class CompletionEncoder(nn.Module):
    """Huang et al.'s encoder and dilated bottleneck (width c).

    Returns the bottleneck ``(B, 4c, H/4, W/4)`` and the skip features at 1/4
    ``(4c)`` and 1/2 ``(2c)`` resolution.
    """

    def __init__(self, in_channels: int, c: int, sn: bool):
        super().__init__()
        self.e1 = GatedConv2d(in_channels, c, 5, spectral_norm=sn)
        self.e2 = GatedConv2d(c, 2 * c, 3, stride=2, spectral_norm=sn)
        self.e3 = GatedConv2d(2 * c, 2 * c, 3, spectral_norm=sn)
        self.e4 = GatedConv2d(2 * c, 4 * c, 3, stride=2, spectral_norm=sn)
        self.e5 = GatedConv2d(4 * c, 4 * c, 3, spectral_norm=sn)
        self.e6 = GatedConv2d(4 * c, 4 * c, 3, spectral_norm=sn)
        self.dilated = nn.Sequential(
            *(GatedConv2d(4 * c, 4 * c, 3, dilation=d, spectral_norm=sn) for d in (2, 4, 8, 16))
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.e1(x)
        half = self.e3(self.e2(x))
        quarter = self.e6(self.e5(self.e4(half)))
        return self.dilated(quarter), quarter, half


class CompletionDecoder(nn.Module):
    """Huang et al.'s decoder with additive skips; ``out_channels`` raw outputs.

    The validity mask and the push-pull fill level are concatenated before the last
    gated layer, so the head sees where the raw depth was missing and how far away the
    nearest measurement is.
    """

    N_GUIDE = 2

    def __init__(self, c: int, out_channels: int, sn: bool):
        super().__init__()
        self.d1 = GatedConv2d(4 * c, 4 * c, 3, spectral_norm=sn)
        self.d2 = GatedConv2d(4 * c, 4 * c, 3, spectral_norm=sn)
        self.up1 = GatedConv2d(4 * c, 2 * c, 3, spectral_norm=sn)
        self.d3 = GatedConv2d(2 * c, 2 * c, 3, spectral_norm=sn)
        self.up2 = GatedConv2d(2 * c, c, 3, spectral_norm=sn)
        self.d4 = GatedConv2d(c, c, 3, spectral_norm=sn)
        self.d5 = GatedConv2d(c + self.N_GUIDE, c // 2, 3, spectral_norm=sn)
        self.out = nn.Conv2d(c // 2, out_channels, 3, padding=1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, bottleneck: torch.Tensor, quarter: torch.Tensor, half: torch.Tensor,
                guide: torch.Tensor) -> torch.Tensor:
        x = self.d2(self.d1(bottleneck + quarter))
        x = self.up1(upsample_to(x, half.shape[-2:])) + half
        x = self.d3(x)
        x = self.d4(self.up2(upsample_to(x, guide.shape[-2:])))
        return self.out(self.d5(torch.cat([x, guide], dim=1)))


class CompletionNet(nn.Module):
    """Probabilistic depth completion: ``input -> (depth_m, sigma_m)``.

    Input ``(B, 10, H, W)`` from :func:`pdcmap.completion.inputs.completion_input`
    (RGB, scaled raw depth, validity mask, normals, occlusion/crease probabilities).
    The depth head predicts a residual (``residual_scale_m`` per unit) on top of a base
    depth: the raw depth where valid, its push-pull fill elsewhere; an untrained net
    therefore outputs the push-pull fill. Sigma is ``sigma_unit_m * softplus(u) +
    sigma_eps_m`` > 0.

    Returns
    -------
    depth : Tensor, (B, 1, H, W)
        Completed depth in metres.
    sigma : Tensor, (B, 1, H, W)
        Standard deviation in metres (> 0).
    """

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = config = config or ModelConfig()
        c, sn = config.width, config.spectral_norm
        self.encoder = CompletionEncoder(COMPLETION_CHANNELS + 2, c, sn)
        self.shared = config.variant == "shared_decoder"
        if self.shared:
            self.decoder = CompletionDecoder(c, 2, sn)
        else:
            self.depth_decoder = CompletionDecoder(c, 1, sn)
            self.sigma_decoder = CompletionDecoder(c, 1, sn)
        # softplus(b) * unit + eps = sigma_init at zero output weights.
        target = (config.sigma_init_m - config.sigma_eps_m) / config.sigma_unit_m
        bias = math.log(math.expm1(target))
        self.sigma_head().bias.data[-1:] = bias

    def sigma_head(self) -> nn.Conv2d:
        """The output convolution whose last channel is the sigma pre-activation."""
        return self.decoder.out if self.shared else self.sigma_decoder.out

    def encode(self, x: torch.Tensor) -> tuple[tuple[torch.Tensor, ...], torch.Tensor, torch.Tensor]:
        """The shared encoder's ``features`` (bottleneck, 1/4 and 1/2 skips), the decoders'
        ``guide`` (validity, push-pull fill level) and the base depth ``filled`` (the
        push-pull fill, in units of ``depth_norm_m``); what every decoder head reads."""
        depth_in = x[:, CH_DEPTH:CH_DEPTH + 1]
        valid = x[:, CH_MASK:CH_MASK + 1]
        filled, level = push_pull_fill(depth_in, valid)
        features = self.encoder(torch.cat([x, filled, level], dim=1))
        return features, torch.cat([valid, level], dim=1), filled

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.decode(*self.encode(x))

    def decode(self, features: tuple[torch.Tensor, ...], guide: torch.Tensor, filled: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """Depth and sigma (metres) from :meth:`encode`'s outputs."""
        cfg = self.config
        if self.shared:
            out = self.decoder(*features, guide).float()
            residual, u = out[:, :1], out[:, 1:]
        else:
            residual = self.depth_decoder(*features, guide).float()
            u = self.sigma_decoder(*features, guide).float()
        base = filled.float() * cfg.depth_norm_m
        depth = base + cfg.residual_scale_m * residual
        sigma = cfg.sigma_unit_m * F.softplus(u) + cfg.sigma_eps_m
        return depth, sigma

    def depth_parameters(self) -> list[nn.Parameter]:
        """Encoder and depth-decoder parameters (frozen in the ``frozen`` variant)."""
        if self.shared:
            raise ValueError("the shared-decoder variant has no separate depth decoder")
        return list(self.encoder.parameters()) + list(self.depth_decoder.parameters())


def build_networks(config: ModelConfig) -> dict[str, nn.Module]:
    """The four networks of a model, freshly initialised (call after seeding torch)."""
    return {
        "normals": NormalNet(config.normals_width, config.aux_downsample, config.normals_depth_slopes),
        "boundaries": BoundaryNet(config.boundary_width, config.aux_downsample),
        "completion": CompletionNet(config),
        "bc": BoundaryConsistencyNet(config.bc_width),
    }


class ResidualNet(nn.Module):
    """Geometry-guided residual completion: a U-Net that corrects the ``geometry`` method.

    Input: the features of :func:`pdcmap.completion.residual.residual_features`
    ``(B, RESIDUAL_CHANNELS, H, W)``, H and W multiples of ``2 ** levels``. Output
    (:meth:`forward`): the log-depth correction ``r`` of the geometry's depth,
    ``log z = log z_geometry + r``, and the scale ``b`` of the log-depth error (Laplace or
    Gaussian; ``sigma_per_scale * b`` is its standard deviation), both ``(B, 1, H, W)``.

    Each correction is ``r_max tanh(. / r_max)`` (at most a factor ``exp(r_max)`` either
    way) plus a learned gate that moves the estimate towards the nearest-measurement fill
    in log space. The head starts at zero, so an untrained network returns (nearly) the
    geometry.

    With ``causes=True`` the network models why a pixel has no depth: it predicts the
    probability ``p`` that the pixel lies beyond the sensor's range and one correction
    and scale per cause (range / other: material, grazing, shadow, edge), and
    :meth:`forward` returns the mixture's mean and standard deviation in log depth
    (``var = p v_range + (1-p) v_other + p (1-p) (r_range - r_other)^2``), so a pixel whose
    cause is unclear gets an estimate between the two and a sigma that covers both.
    """

    def __init__(self, width: int = 8, levels: int = 4, r_max: float = 2.0, b_init: float = 0.3,
                 causes: bool = False, sigma_per_scale: float = 1.0, extra_channels: int = 0):
        super().__init__()
        self.r_max = float(r_max)
        self.causes = bool(causes)
        self.sigma_per_scale = float(sigma_per_scale)
        self.net = UNet(RESIDUAL_CHANNELS + extra_channels, 6 if causes else 3, width, levels=levels)
        nn.init.zeros_(self.net.head.weight)
        nn.init.zeros_(self.net.head.bias)
        self.b_offset = math.log(math.expm1(b_init))

    def components(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """The raw outputs: ``r`` and ``b`` (``(B, K, H, W)``, K = 2 causes or 1) and,
        with causes, ``range_logit`` ``(B, 1, H, W)``."""
        out = self.net(x)
        k = 2 if self.causes else 1
        # share of the nearest fill in the log-depth estimate (starts near 0.05)
        gate = torch.sigmoid(out[:, 2 * k:2 * k + 1] - 3.0)
        log_ratio = x[:, RES_LOG_NEAREST:RES_LOG_NEAREST + 1] - x[:, RES_LOG_GEOMETRY:RES_LOG_GEOMETRY + 1]
        parts = {"r": self.r_max * torch.tanh(out[:, 0:k] / self.r_max) + gate * log_ratio,
                 "b": F.softplus(out[:, k:2 * k] + self.b_offset) + 0.01}
        if self.causes:
            parts["range_logit"] = out[:, 5:6]
        return parts

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        parts = self.components(x)
        if not self.causes:
            return parts["r"], parts["b"]
        p = torch.sigmoid(parts["range_logit"])
        r_range, r_other = parts["r"][:, 0:1], parts["r"][:, 1:2]
        s2 = (self.sigma_per_scale * parts["b"]) ** 2
        r = p * r_range + (1 - p) * r_other
        var = p * s2[:, 0:1] + (1 - p) * s2[:, 1:2] + p * (1 - p) * (r_range - r_other) ** 2
        return r, torch.sqrt(var) / self.sigma_per_scale
