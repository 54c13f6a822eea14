"""Completion networks: shapes, variant structure, sigma > 0, gated convs, push-pull fill."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from completion_toy import one_thread, randomise, tiny_model_config  # noqa: F401
from pdcmap.completion.config import ModelConfig
from pdcmap.completion.inputs import COMPLETION_CHANNELS
from pdcmap.completion.layers import GatedConv2d, push_pull_fill, remove_spectral_norm
from pdcmap.completion.networks import (
    BoundaryConsistencyNet,
    BoundaryNet,
    CompletionNet,
    NormalNet,
    build_networks,
    depth_slopes,
)
from pdcmap.errors import ConfigError

pytestmark = pytest.mark.usefixtures("one_thread")


def _input(b=2, h=48, w=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, COMPLETION_CHANNELS, h, w, generator=g)
    mask = (torch.rand(b, 1, h, w, generator=g) > 0.3).float()
    x[:, 3:4] = x[:, 3:4] * 0.5 * mask
    x[:, 4:5] = mask
    return x


def test_gated_conv_shapes_and_gating():
    conv = GatedConv2d(3, 5, 3, stride=2)
    y = conv(torch.randn(1, 3, 17, 20))
    assert y.shape == (1, 5, 9, 10)
    # A gate pushed to -inf silences the output; LeakyReLU keeps 0.2 of negative features.
    with torch.no_grad():
        conv.conv.bias[5:] = -1e4
    assert conv(torch.randn(1, 3, 8, 8)).abs().max() < 1e-6
    dil = GatedConv2d(4, 4, 3, dilation=16)
    assert dil(torch.randn(1, 4, 12, 16)).shape == (1, 4, 12, 16)


def test_spectral_norm_bounds_the_weight_and_bakes_exactly():
    conv = GatedConv2d(4, 6, 3, spectral_norm=True)
    with torch.no_grad():
        conv.conv.parametrizations.weight.original.mul_(50.0)
    conv.train()
    for _ in range(20):  # power iterations converge
        conv(torch.randn(1, 4, 8, 8))
    w = conv.conv.weight.detach().reshape(12, -1)
    assert torch.linalg.matrix_norm(w, ord=2) == pytest.approx(1.0, rel=0.05)
    conv.eval()
    x = torch.randn(2, 4, 10, 10)
    ref = conv(x)
    baked = remove_spectral_norm(conv)
    assert not any("parametrizations" in k for k in baked.state_dict())
    torch.testing.assert_close(baked(x), ref)


def test_push_pull_fill_keeps_valid_and_interpolates_holes():
    h, w = 32, 40
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    depth = (2.0 + 0.05 * u)[None, None]  # a ramp
    valid = torch.ones_like(depth)
    valid[..., 10:20, 12:25] = 0
    filled, level = push_pull_fill(depth * valid, valid)
    assert torch.equal(filled[valid > 0], depth[valid > 0])
    assert torch.all(level[valid > 0] == 0)
    hole = valid == 0
    assert torch.all(level[hole] > 0)
    # Filled values lie within the range of the surrounding data, not at 0.
    assert filled[hole].min() > 2.0 and filled[hole].max() < 2.0 + 0.05 * w
    # The centre of the hole is farther (a coarser level) from data than its rim.
    assert level[0, 0, 15, 18] > level[0, 0, 10, 12]
    # No valid pixel at all: zeros, not NaN.
    f0, _ = push_pull_fill(torch.zeros(1, 1, 8, 8), torch.zeros(1, 1, 8, 8))
    assert torch.all(f0 == 0)


@pytest.mark.parametrize("variant", ["two_decoders", "shared_decoder", "frozen"])
def test_completion_net_shapes_and_positive_sigma(variant):
    cfg = tiny_model_config(variant=variant)
    net = randomise(CompletionNet(cfg), seed=1)
    depth, sigma = net(_input())
    assert depth.shape == sigma.shape == (2, 1, 48, 64)
    assert torch.all(sigma >= cfg.sigma_eps_m)
    assert torch.isfinite(depth).all()


def test_untrained_net_outputs_the_fill_and_initial_sigma():
    cfg = tiny_model_config()
    net = CompletionNet(cfg)
    x = _input(1)
    depth, sigma = net(x)
    filled, _ = push_pull_fill(x[:, 3:4], x[:, 4:5])
    torch.testing.assert_close(depth, filled * cfg.depth_norm_m)
    torch.testing.assert_close(sigma, torch.full_like(sigma, cfg.sigma_init_m))


def test_variant_structure():
    two = CompletionNet(tiny_model_config(variant="two_decoders"))
    shared = CompletionNet(tiny_model_config(variant="shared_decoder"))
    assert hasattr(two, "depth_decoder") and hasattr(two, "sigma_decoder") and not hasattr(two, "decoder")
    assert hasattr(shared, "decoder") and not hasattr(shared, "sigma_decoder")
    assert shared.decoder.out.out_channels == 2 and two.sigma_decoder.out.out_channels == 1
    frozen = CompletionNet(tiny_model_config(variant="frozen"))
    assert frozen.state_dict().keys() == two.state_dict().keys()
    n_two = sum(p.numel() for p in two.parameters())
    n_shared = sum(p.numel() for p in shared.parameters())
    assert n_shared < n_two
    # Width scales the encoder: the paper's c = 64 has 4c = 256 bottleneck channels.
    paper = CompletionNet(ModelConfig(width=64))
    assert paper.encoder.dilated[3].conv.out_channels == 2 * 256
    assert [m.conv.dilation[0] for m in paper.encoder.dilated] == [2, 4, 8, 16]
    assert paper.encoder.e1.conv.kernel_size == (5, 5)
    # The depth decoder and the uncertainty decoder are separate parameters.
    with pytest.raises(ValueError):
        shared.depth_parameters()
    ids = {id(p) for p in two.depth_parameters()}
    assert not ids & {id(p) for p in two.sigma_decoder.parameters()}


@pytest.mark.parametrize("downsample", [1, 2])
def test_auxiliary_networks(downsample):
    x = _input(1)
    normals = NormalNet(4, downsample)(x[:, :5])
    assert normals.shape == (1, 3, 48, 64)
    torch.testing.assert_close(normals.norm(dim=1), torch.ones(1, 48, 64), atol=1e-4, rtol=0)
    assert BoundaryNet(4, downsample)(x[:, :3]).shape == (1, 3, 48, 64)
    edges = BoundaryConsistencyNet(4)(x[:, 3:4])
    assert edges.shape == (1, 1, 48, 64) and edges.min() >= 0 and edges.max() <= 1
    nets = build_networks(tiny_model_config())
    assert set(nets) == {"normals", "boundaries", "completion", "bc"}


def _plane_depth(tilt_u: float, tilt_v: float, h: int = 48, w: int = 64, z0: float = 2.0) -> torch.Tensor:
    """Depth ``(1, 1, h, w)`` of a plane through (0, 0, z0) tilted by these angles (rad)
    about the image axes, seen by a pinhole camera of focal length w pixels."""
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    x, y = (u - w / 2) / w, (v - h / 2) / w
    normal = torch.tensor([math.sin(tilt_u), math.sin(tilt_v), -1.0], dtype=torch.float64)
    # ray (x, y, 1) * z meets the plane n . (p - (0, 0, z0)) = 0
    z = normal[2] * z0 / (normal[0] * x + normal[1] * y + normal[2])
    return z.float()[None, None]


def test_depth_slopes_are_the_plane_tilt_and_scale_free():
    flat = depth_slopes(_plane_depth(0.0, 0.0))
    assert flat.shape == (1, 2, 48, 64)
    torch.testing.assert_close(flat[..., 1:-1, 1:-1], torch.zeros(1, 2, 46, 62), atol=1e-5, rtol=0)
    for tilt_u, tilt_v in ((0.5, 0.0), (-0.3, 0.4)):
        s = depth_slopes(_plane_depth(tilt_u, tilt_v))
        centre = s[0, :, 24, 32]
        # at the image centre the slope is the tangent of the tilt: atan gives the angle
        assert centre[0].item() == pytest.approx(math.atan(math.sin(tilt_u)), abs=0.02)
        assert centre[1].item() == pytest.approx(math.atan(math.sin(tilt_v)), abs=0.02)
        # the same surface in millimetres, or twice as far, has the same slopes
        torch.testing.assert_close(depth_slopes(1000 * _plane_depth(tilt_u, tilt_v)), s, atol=1e-4, rtol=0)
        torch.testing.assert_close(depth_slopes(_plane_depth(tilt_u, tilt_v, z0=4.0)), s, atol=1e-4, rtol=0)
    # an occluding edge (1 m against 5 m) stays bounded
    edge = torch.full((1, 1, 16, 16), 5.0)
    edge[..., :8] = 1.0
    jump = depth_slopes(edge)
    assert jump.abs().max() < math.pi / 2 and jump[0, 0, 8, 7] > 1.4


def test_normal_net_with_depth_slopes():
    x = _input(1)[:, :5]
    plain, sloped = NormalNet(4), NormalNet(4, depth_slopes=True)
    assert sloped.net.down[0][0].in_channels == plain.net.down[0][0].in_channels + 2
    out = sloped(x)
    assert out.shape == (1, 3, 48, 64)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(1, 48, 64), atol=1e-4, rtol=0)
    # the option is part of the architecture, and the built network follows it
    on = tiny_model_config(normals_depth_slopes=True)
    assert on.architecture() != tiny_model_config().architecture()
    assert build_networks(on)["normals"].depth_slopes and not build_networks(tiny_model_config())["normals"].depth_slopes


def test_model_config_validation():
    with pytest.raises(ValueError, match="variant"):
        ModelConfig(variant="three_decoders")
    with pytest.raises(ValueError, match="even"):
        ModelConfig(width=7)
    with pytest.raises(ValueError, match="aux_downsample"):
        ModelConfig(aux_downsample=4, multiple=16)
    from pdcmap.config import from_dict

    with pytest.raises(ConfigError):
        from_dict(ModelConfig, {"widht": 8})
    assert ModelConfig(variant="frozen").architecture() == ModelConfig().architecture()
    assert ModelConfig(width=48).architecture() != ModelConfig().architecture()


def test_sigma_decoder_sees_the_validity_mask():
    """Changing only the mask channel changes sigma even where nothing else differs."""
    net = randomise(CompletionNet(tiny_model_config()), seed=3)
    x = _input(1)
    y = x.clone()
    y[:, 4:5] = 1.0 - y[:, 4:5]
    _, s1 = net(x)
    _, s2 = net(y)
    assert not np.allclose(s1.detach().numpy(), s2.detach().numpy())
