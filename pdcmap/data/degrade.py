"""Sensor degradation: ground-truth depth -> what a structured-light RGB-D camera returns.

Follows DESIGN.md §1.3. In order:

1. Axial noise (Nguyen et al. 2012): ``sigma_z(z) = 0.0012 + 0.0019 (z - 0.4)^2`` m for
   incidence angles up to 60 deg, plus ``1e-4 theta^2 / (sqrt(z) (pi/2 - theta)^2)``
   beyond. The noise is drawn so that, after step 2, each pixel's error has this
   standard deviation (the blur would otherwise shrink it by ~36 %).
2. Gaussian blur with sigma 0.5 px, not mixing pixels across depth discontinuities.
3. Holes, each labelled with its cause (``pdcmap.data.frame.HOLE_*``; where several
   causes apply, the first in this order is recorded):
   ``no_surface`` (the ray hit nothing), ``range`` (outside [0.8, 6.0] m),
   ``material`` (specular / dark / transparent surfaces lose most pixels in spatially
   coherent blobs; every surface loses a few blobs), ``shadow`` (not visible from the
   projector, computed by ray casting, see
   :meth:`pdcmap.data.render.Renderer.projector_shadow`), ``grazing`` (incidence beyond
   ~80 deg) and ``edge`` (thin invalid bands along occlusion boundaries).

Glass is seen through: where a transparent pane does not drop out, the sensor measures
the surface behind it (``depth_behind``) — a wrong but realistic reading.

Every random draw comes from the ``numpy.random.Generator`` passed in, so the result is
deterministic given its state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import ndtr

from pdcmap._numba import njit
from pdcmap.data.frame import (
    BOUNDARY_OCCLUSION,
    HOLE_EDGE,
    HOLE_GRAZING,
    HOLE_MATERIAL,
    HOLE_NONE,
    HOLE_NO_SURFACE,
    HOLE_RANGE,
    HOLE_SHADOW,
    Intrinsics,
)


@dataclass
class DegradationConfig:
    """Rates and parameters of the sensor model (defaults: DESIGN.md §1.3).

    Attributes
    ----------
    enabled : bool
        False returns the ground truth unchanged (only ``no_surface`` holes).
    min_range, max_range : float
        Valid measurement range in metres.
    noise : bool
        Add axial noise.
    noise_a, noise_b, noise_z0 : float
        Nguyen model ``a + b (z - z0)^2`` (metres).
    noise_angle_coeff : float
        Coefficient of the angle term ``c theta^2 / (sqrt(z) (pi/2 - theta)^2)``.
    noise_angle_start_deg : float
        Incidence angle beyond which the angle term applies.
    max_angle_deg : float
        Angle at which the angle term is evaluated at most (it diverges at 90 deg).
    blur_sigma_px : float
        Gaussian blur of the noisy depth (0 disables).
    blur_edge_rel : float
        Neighbours differing by more than this fraction of the depth are not mixed.
    compensate_blur : bool
        Scale the noise so that its standard deviation after the blur matches the model.
    specular_dropout, dark_dropout, transparent_dropout : float
        Fraction of the pixels of such materials that return nothing.
    base_dropout : float
        Fraction of the pixels of any surface lost in random blobs.
    blob_scale_px : float
        Correlation length of the dropout blobs at 640 px image width (scaled with the
        width).
    grazing_angle_deg, grazing_jitter_deg : float
        Pixels seen at more than ``grazing_angle_deg`` (varied by a smooth random field
        of +-``grazing_jitter_deg``) return nothing.
    projector_shadows : bool
        Drop pixels not visible from the projector (needs the shadow mask).
    baseline_m : float
        Projector offset along the camera x axis in metres.
    edge_band_px : int
        Half-width of the invalid bands around occlusion boundaries (0 disables).
    edge_dropout : float
        Fraction of the band pixels that are lost.
    rgb_noise_std : float
        Standard deviation of additive colour noise (fraction of full scale).
    """

    enabled: bool = True
    min_range: float = 0.8
    max_range: float = 6.0
    noise: bool = True
    noise_a: float = 0.0012
    noise_b: float = 0.0019
    noise_z0: float = 0.4
    noise_angle_coeff: float = 1e-4
    noise_angle_start_deg: float = 60.0
    max_angle_deg: float = 85.0
    blur_sigma_px: float = 0.5
    blur_edge_rel: float = 0.05
    compensate_blur: bool = True
    specular_dropout: float = 0.85
    dark_dropout: float = 0.7
    transparent_dropout: float = 0.6
    base_dropout: float = 0.01
    blob_scale_px: float = 5.0
    grazing_angle_deg: float = 80.0
    grazing_jitter_deg: float = 3.0
    projector_shadows: bool = True
    baseline_m: float = 0.075
    edge_band_px: int = 1
    edge_dropout: float = 0.7
    rgb_noise_std: float = 0.008


def nguyen_sigma(z: np.ndarray, theta: np.ndarray | float = 0.0, config: DegradationConfig | None = None) -> np.ndarray:
    """Axial noise standard deviation in metres (Nguyen et al. 2012).

    Parameters
    ----------
    z : ndarray
        Depth in metres.
    theta : ndarray or float
        Incidence angle in radians (between the viewing ray and the surface normal).
    config : DegradationConfig, optional

    Returns
    -------
    ndarray
        ``a + b (z - z0)^2``, plus ``c theta^2 / (sqrt(z) (pi/2 - theta)^2)`` where
        ``theta`` exceeds ``noise_angle_start_deg`` (theta capped at ``max_angle_deg``).
    """
    cfg = config or DegradationConfig()
    z = np.asarray(z, dtype=np.float64)
    th = np.minimum(np.asarray(theta, dtype=np.float64), math.radians(cfg.max_angle_deg))
    sigma = cfg.noise_a + cfg.noise_b * (z - cfg.noise_z0) ** 2
    angle = cfg.noise_angle_coeff * th**2 / (np.sqrt(np.maximum(z, 1e-6)) * (math.pi / 2 - th) ** 2)
    return sigma + np.where(th > math.radians(cfg.noise_angle_start_deg), angle, 0.0)


def blur_kernel(sigma_px: float) -> np.ndarray:
    """Normalised 2D Gaussian kernel, (2r+1, 2r+1) with ``r = max(1, ceil(2 sigma))``."""
    r = max(1, int(math.ceil(2 * sigma_px)))
    x = np.arange(-r, r + 1)
    g = np.exp(-0.5 * (x / max(sigma_px, 1e-6)) ** 2)
    k = np.outer(g, g)
    return k / k.sum()


def edge_aware_blur(depth: np.ndarray, sigma_px: float, edge_rel: float) -> np.ndarray:
    """Gaussian blur of valid depth that does not mix pixels across depth jumps.

    A neighbour contributes only if it is valid and within ``edge_rel * z`` of the
    centre pixel's depth; weights are renormalised per pixel. Invalid pixels stay 0.
    """
    k = blur_kernel(sigma_px)
    out = _edge_aware_blur_kernel(np.ascontiguousarray(depth, dtype=np.float64), k, float(edge_rel))
    return out.astype(depth.dtype)


@njit(cache=True)
def _edge_aware_blur_kernel(depth, k, edge_rel):
    h, w = depth.shape
    r = k.shape[0] // 2
    out = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            z = depth[i, j]
            if not (z > 0):
                continue
            tol = edge_rel * z
            acc = 0.0
            wsum = 0.0
            for di in range(-r, r + 1):
                ii = i + di
                if ii < 0 or ii >= h:
                    continue
                for dj in range(-r, r + 1):
                    jj = j + dj
                    if jj < 0 or jj >= w:
                        continue
                    nb = depth[ii, jj]
                    if nb > 0 and abs(nb - z) <= tol:
                        wt = k[di + r, dj + r]
                        acc += wt * nb
                        wsum += wt
            out[i, j] = acc / wsum
    return out


def coherent_uniform_field(shape: tuple[int, int], scale_px: float, rng: np.random.Generator) -> np.ndarray:
    """A smooth random field with uniform marginal distribution on [0, 1], (H, W) float32.

    White noise on a grid coarsened by ``scale_px / 2``, blurred, upsampled bilinearly and
    mapped through the normal CDF after standardisation: thresholding at ``p`` keeps a
    fraction ``p`` of the pixels, in blobs of about ``scale_px`` pixels.
    """
    h, w = shape
    step = max(1.0, scale_px / 2)
    gh, gw = max(2, int(math.ceil(h / step)) + 2), max(2, int(math.ceil(w / step)) + 2)
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    g = cv2.GaussianBlur(g, (0, 0), sigmaX=1.0, borderType=cv2.BORDER_REFLECT)
    g = cv2.resize(g, (int(round(gw * step)), int(round(gh * step))), interpolation=cv2.INTER_LINEAR)[:h, :w]
    g = (g - g.mean()) / max(float(g.std()), 1e-9)
    return ndtr(g).astype(np.float32)


def incidence_angle(normals: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Angle in radians between each pixel's viewing ray and its camera-frame normal, (H, W)."""
    h, w = intrinsics.height, intrinsics.width
    u = (np.arange(w) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(h) - intrinsics.cy) / intrinsics.fy
    d = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), axis=-1)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    cos = np.abs(np.einsum("ijk,ijk->ij", d, np.asarray(normals, dtype=np.float64)))
    return np.arccos(np.clip(cos, 0.0, 1.0))


def degrade_depth(
    depth_gt: np.ndarray,
    normals: np.ndarray,
    material: np.ndarray,
    material_flags: np.ndarray,
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    config: DegradationConfig | None = None,
    *,
    boundary: np.ndarray | None = None,
    depth_behind: np.ndarray | None = None,
    shadow: np.ndarray | None = None,
    cos_incidence: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Turn ground-truth depth into raw sensor depth, with the cause of every hole.

    Parameters
    ----------
    depth_gt : ndarray, (H, W) float
        Ground-truth depth in metres (0 = no surface).
    normals : ndarray, (H, W, 3)
        Unit camera-frame normals.
    material : ndarray, (H, W) int
        Material index per pixel (-1 = none).
    material_flags : ndarray, (M, 3) bool
        ``(specular, dark, transparent)`` per material
        (:meth:`pdcmap.data.scenes.Scene.material_flags`).
    intrinsics : Intrinsics
    rng : numpy.random.Generator
    config : DegradationConfig, optional
    boundary : ndarray, (H, W) uint8, optional
        ``boundary_gt`` (edge bands follow its occlusion pixels).
    depth_behind : ndarray, (H, W), optional
        Depth of the surface behind transparent pixels (0 = nothing).
    shadow : ndarray, (H, W) bool, optional
        Projector shadow mask.
    cos_incidence : ndarray, (H, W), optional
        Cosine of the incidence angle, if already known (else computed from ``normals``).

    Returns
    -------
    depth : ndarray, (H, W) float32
        Raw depth in metres, 0 where invalid.
    hole_cause : ndarray, (H, W) uint8
        ``HOLE_NONE`` where ``depth > 0``, otherwise the ``HOLE_*`` cause.
    """
    cfg = config or DegradationConfig()
    z_gt = np.asarray(depth_gt, dtype=np.float64)
    h, w = z_gt.shape
    if (h, w) != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth is {w}x{h} but intrinsics are {intrinsics.width}x{intrinsics.height}")
    surface = np.isfinite(z_gt) & (z_gt > 0)
    mat = np.asarray(material)
    flags = np.asarray(material_flags, dtype=bool).reshape(-1, 3)
    has_mat = surface & (mat >= 0)
    # Per-pixel flag bits: 1 specular, 2 dark, 4 transparent.
    table = ((flags[:, 0] * 1 + flags[:, 1] * 2 + flags[:, 2] * 4).astype(np.uint8) if len(flags)
             else np.zeros(1, np.uint8))
    kind = np.where(has_mat, table[np.where(has_mat, mat, 0)], 0).astype(np.uint8)
    if not cfg.enabled:
        z = np.where(surface, z_gt, 0.0).astype(np.float32)
        return z, np.where(surface, HOLE_NONE, HOLE_NO_SURFACE).astype(np.uint8)

    scale = cfg.blob_scale_px * w / 640.0
    field_material = coherent_uniform_field((h, w), scale, rng)
    field_base = coherent_uniform_field((h, w), 3 * scale, rng)
    field_grazing = coherent_uniform_field((h, w), 4 * scale, rng)

    if cos_incidence is not None:
        theta = np.arccos(np.clip(np.asarray(cos_incidence, dtype=np.float64), 0.0, 1.0))
    else:
        theta = incidence_angle(normals, intrinsics)
    behind = np.zeros((h, w)) if depth_behind is None else np.asarray(depth_behind, dtype=np.float64)
    noise = rng.standard_normal((h, w)) if cfg.noise else np.zeros((h, w))
    gain = 1.0
    if cfg.blur_sigma_px > 0 and cfg.compensate_blur:
        gain = 1.0 / math.sqrt(float(np.sum(blur_kernel(cfg.blur_sigma_px) ** 2)))
    # Step 1: material dropout, what the sensor looks at (through glass unless the pane
    # drops out), and the noisy depth.
    z, material_hole, see_through, measured = _measure_kernel(
        np.where(surface, z_gt, 0.0), kind, field_material, field_base, behind, theta, noise,
        cfg.specular_dropout, cfg.dark_dropout, cfg.transparent_dropout, cfg.base_dropout,
        cfg.noise_a, cfg.noise_b, cfg.noise_z0, cfg.noise_angle_coeff, math.radians(cfg.noise_angle_start_deg),
        math.radians(cfg.max_angle_deg), gain)
    # Step 2: blur.
    if cfg.blur_sigma_px > 0:
        z = edge_aware_blur(z, cfg.blur_sigma_px, cfg.blur_edge_rel)
    # Step 3: the remaining holes and their causes.
    shadow_arr = (np.asarray(shadow, dtype=bool) if (cfg.projector_shadows and shadow is not None)
                  else np.zeros((h, w), bool))
    band = np.zeros((h, w), dtype=bool)
    if boundary is not None and cfg.edge_band_px > 0:
        occ = (np.asarray(boundary) == BOUNDARY_OCCLUSION).astype(np.uint8)
        size = 2 * cfg.edge_band_px + 1
        band = (cv2.dilate(occ, np.ones((size, size), np.uint8)) > 0) & (rng.random((h, w)) < cfg.edge_dropout)
    grazing_limit = np.deg2rad(cfg.grazing_angle_deg) + np.deg2rad(cfg.grazing_jitter_deg) * (2 * field_grazing - 1)
    depth, cause = _classify_kernel(z, z_gt, surface, material_hole, see_through, measured, shadow_arr, theta,
                                    grazing_limit, band, cfg.min_range, cfg.max_range)
    return depth, cause


@njit(cache=True)
def _measure_kernel(z_gt, kind, field_material, field_base, behind, theta, noise, p_spec, p_dark, p_glass,
                    p_base, a, b, z0, c_angle, angle_start, angle_max, gain):
    """Per pixel: material dropout, see-through glass, Nguyen noise (see :func:`degrade_depth`)."""
    h, w = z_gt.shape
    z = np.zeros((h, w))
    material_hole = np.zeros((h, w), dtype=np.bool_)
    see_through = np.zeros((h, w), dtype=np.bool_)
    measured = np.zeros((h, w), dtype=np.bool_)
    for i in range(h):
        for j in range(w):
            zg = z_gt[i, j]
            if not (zg > 0):
                continue
            k = kind[i, j]
            p = 0.0
            if k & 1:
                p = max(p, p_spec)
            if k & 2:
                p = max(p, p_dark)
            if k & 4:
                p = max(p, p_glass)
            hole = field_material[i, j] < p or field_base[i, j] < p_base
            material_hole[i, j] = hole
            if hole:
                continue
            zt = zg
            if k & 4:
                see_through[i, j] = True
                zt = behind[i, j]
            if not (zt > 0):
                continue
            measured[i, j] = True
            th = min(theta[i, j], angle_max)
            sigma = a + b * (zt - z0) ** 2
            if th > angle_start:
                sigma += c_angle * th * th / (np.sqrt(zt) * (np.pi / 2 - th) ** 2)
            zn = zt + gain * sigma * noise[i, j]
            z[i, j] = zn if zn > 0 else 0.0
    return z, material_hole, see_through, measured


@njit(cache=True)
def _classify_kernel(z, z_gt, surface, material_hole, see_through, measured, shadow, theta, grazing_limit, band,
                     min_range, max_range):
    """Hole causes in priority order (no_surface, range, material, shadow, grazing, edge)."""
    h, w = z.shape
    depth = np.zeros((h, w), dtype=np.float32)
    cause = np.zeros((h, w), dtype=np.uint8)
    for i in range(h):
        for j in range(w):
            if not surface[i, j]:
                cause[i, j] = HOLE_NO_SURFACE
                continue
            m = measured[i, j]
            if see_through[i, j] and not m:
                cause[i, j] = HOLE_NO_SURFACE
                continue
            rz = z[i, j] if m else z_gt[i, j]
            if rz < min_range or rz > max_range:
                cause[i, j] = HOLE_RANGE
            elif material_hole[i, j]:
                cause[i, j] = HOLE_MATERIAL
            elif shadow[i, j]:
                cause[i, j] = HOLE_SHADOW
            elif theta[i, j] > grazing_limit[i, j]:
                cause[i, j] = HOLE_GRAZING
            elif band[i, j]:
                cause[i, j] = HOLE_EDGE
            else:
                depth[i, j] = z[i, j]
    return depth, cause


def degrade_rgb(rgb: np.ndarray, rng: np.random.Generator, config: DegradationConfig | None = None) -> np.ndarray:
    """Additive Gaussian colour noise (``rgb_noise_std`` of full scale); uint8 in and out."""
    cfg = config or DegradationConfig()
    if not cfg.enabled or cfg.rgb_noise_std <= 0:
        return np.asarray(rgb, dtype=np.uint8).copy()
    noise = rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(255.0 * cfg.rgb_noise_std)
    return np.clip(np.asarray(rgb, dtype=np.float32) + noise, 0, 255).round().astype(np.uint8)
