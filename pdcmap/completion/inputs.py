"""Network input tensors from RGB-D frames (DESIGN.md §2.1), resizing and padding.

Channel layout of the completion input ``(B, 10, H, W)``:

====  ==========================================================
0-2   RGB / 255
3     raw depth / ``depth_norm_m`` (0 where invalid)
4     validity mask (1 = raw depth measured)
5-7   predicted unit normals (camera frame, in [-1, 1])
8-9   predicted probabilities of occlusion and crease boundaries
====  ==========================================================

Channel layout of the residual network's input ``(B, 17, H, W)``
(:func:`pdcmap.completion.residual.residual_features`; depths in log space relative to
the frame's median measured depth ``m`` or its far depth ``f``, the 99th percentile, so
that the network sees no absolute scale):

=====  ==========================================================
0-2    RGB / 255
3      validity mask
4      log(raw depth / m) (0 where invalid)
5      log(geometry depth / m)
6      log(nearest-measurement fill / m)
7      log(geometry / nearest)
8      geometry sigma / geometry depth, clipped to [0, 3]
9      distance to the nearest measurement / 32 px (at the model width), at most 4
10-14  the geometry's rule per pixel, one-hot: thin, room plane, end wall, facing wall, free
15     log(geometry depth / f)
16     log(nearest fill / f)
=====  ==========================================================

The normal network takes channels 0-4 (:data:`AUX_CHANNELS`), the boundary network
channels 0-2. Frames are scaled to the model width (aspect kept; depth by nearest
neighbour so holes never blend with measurements) and padded at the bottom and right to
a multiple of 16 with invalid pixels.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

CH_RGB = slice(0, 3)
CH_DEPTH = 3
CH_MASK = 4
CH_NORMALS = slice(5, 8)
CH_BOUNDARY = slice(8, 10)
AUX_CHANNELS = 5
COMPLETION_CHANNELS = 10
RES_LOG_GEOMETRY = 5
RES_LOG_NEAREST = 6
RESIDUAL_CHANNELS = 17


def rgb_to_tensor(rgb: np.ndarray | torch.Tensor) -> torch.Tensor:
    """``(H, W, 3)`` or ``(B, H, W, 3)`` uint8 RGB -> ``(B, 3, H, W)`` float32 in [0, 1]."""
    t = torch.as_tensor(np.asarray(rgb) if not isinstance(rgb, torch.Tensor) else rgb)
    if t.ndim == 3:
        t = t[None]
    if t.ndim != 4 or t.shape[-1] != 3:
        raise ValueError(f"rgb must be (H, W, 3) or (B, H, W, 3), got shape {tuple(t.shape)}")
    return t.permute(0, 3, 1, 2).float().div_(255.0).contiguous()


def clean_depth(depth: torch.Tensor) -> torch.Tensor:
    """Depth with every invalid value (NaN, inf, <= 0) set to 0."""
    return torch.where(torch.isfinite(depth) & (depth > 0), depth, torch.zeros_like(depth))


def depth_to_tensor(depth: np.ndarray | torch.Tensor) -> torch.Tensor:
    """``(H, W)`` or ``(B, H, W)`` depth (metres) -> ``(B, 1, H, W)`` float32, invalid = 0."""
    t = torch.as_tensor(np.asarray(depth, dtype=np.float32) if not isinstance(depth, torch.Tensor) else depth)
    if t.ndim == 2:
        t = t[None]
    if t.ndim != 3:
        raise ValueError(f"depth must be (H, W) or (B, H, W), got shape {tuple(t.shape)}")
    return clean_depth(t.float()[:, None]).contiguous()


def aux_input(rgb: torch.Tensor, depth: torch.Tensor, depth_norm_m: float) -> torch.Tensor:
    """Normal-network input ``(B, 5, H, W)`` from RGB ``(B, 3, H, W)`` in [0, 1] and depth
    ``(B, 1, H, W)`` in metres (0 = invalid)."""
    valid = (depth > 0).to(rgb.dtype)
    return torch.cat([rgb, depth / depth_norm_m * valid, valid], dim=1)


def boundary_probabilities(logits: torch.Tensor) -> torch.Tensor:
    """Occlusion and crease probabilities ``(B, 2, H, W)`` from boundary logits."""
    return torch.softmax(logits.float(), dim=1)[:, 1:3]


def completion_input(rgb: torch.Tensor, depth: torch.Tensor, normals: torch.Tensor,
                     boundary_prob: torch.Tensor, depth_norm_m: float) -> torch.Tensor:
    """Completion-network input ``(B, 10, H, W)``.

    Parameters
    ----------
    rgb : Tensor, (B, 3, H, W)
        In [0, 1].
    depth : Tensor, (B, 1, H, W)
        Raw depth in metres (0 = invalid).
    normals : Tensor, (B, 3, H, W)
        Unit normals (predicted or ground truth).
    boundary_prob : Tensor, (B, 2, H, W)
        Occlusion and crease probabilities.
    depth_norm_m : float
        Depth scaling constant.
    """
    return torch.cat([aux_input(rgb, depth, depth_norm_m), normals.to(rgb.dtype),
                      boundary_prob.to(rgb.dtype)], dim=1)


def scaled_size(height: int, width: int, image_width: int) -> tuple[int, int]:
    """Size ``(h, w)`` of a ``height`` x ``width`` frame scaled to ``image_width`` wide."""
    h = max(1, int(round(height * image_width / width)))
    return h, int(image_width)


def padded_size(height: int, width: int, multiple: int = 16) -> tuple[int, int]:
    """Smallest ``(H, W)`` >= the given size with both multiples of ``multiple``."""
    return (int(math.ceil(height / multiple) * multiple), int(math.ceil(width / multiple) * multiple))


def resize_rgb(rgb: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize ``(B, 3, H, W)`` RGB (antialiased bilinear); a no-op at the same size."""
    if tuple(rgb.shape[-2:]) == tuple(size):
        return rgb
    return F.interpolate(rgb, size=size, mode="bilinear", align_corners=False, antialias=True)


def resize_nearest(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Nearest-neighbour resize of ``(B, C, H, W)`` (depth, masks, labels, normals)."""
    if tuple(image.shape[-2:]) == tuple(size):
        return image
    dtype = image.dtype
    out = F.interpolate(image.float() if not dtype.is_floating_point else image, size=size, mode="nearest-exact")
    return out.to(dtype)


def pad_to(image: torch.Tensor, size: tuple[int, int], value: float = 0.0) -> torch.Tensor:
    """Pad ``(..., H, W)`` at the bottom and right to ``size`` with ``value``."""
    dh = size[0] - image.shape[-2]
    dw = size[1] - image.shape[-1]
    if dh < 0 or dw < 0:
        raise ValueError(f"cannot pad {tuple(image.shape[-2:])} to the smaller {tuple(size)}")
    if dh == 0 and dw == 0:
        return image
    return F.pad(image, (0, dw, 0, dh), value=value)


def resize_back(image: torch.Tensor, size: tuple[int, int], mode: str = "nearest") -> torch.Tensor:
    """Resize a model-resolution output ``(B, C, h, w)`` to the frame's ``size``."""
    if tuple(image.shape[-2:]) == tuple(size):
        return image
    if mode == "nearest":
        return F.interpolate(image, size=size, mode="nearest-exact")
    return F.interpolate(image, size=size, mode="bilinear", align_corners=False)
