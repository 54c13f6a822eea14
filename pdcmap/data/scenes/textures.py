"""Procedural, tileable colour textures of materials (evaluated once per material, cached)."""

from __future__ import annotations

import functools

import numpy as np

from pdcmap.data.scenes.types import Material

TEXTURE_SIZE = 256  # texels per side of a material's tileable texture


_LINEAR_LUT = np.power(np.linspace(0.0, 1.0, 4096), 2.2).astype(np.float32)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-ish (gamma 2.2) 0..1 to linear, through a 4096-entry table (float32)."""
    return _LINEAR_LUT[np.rint(np.clip(c, 0.0, 1.0) * 4095).astype(np.int32)]


def _tileable_noise(rng: np.random.Generator, n: int, sigma_px: float) -> np.ndarray:
    """Smooth, tileable Gaussian noise with unit standard deviation, (n, n).

    White noise low-pass filtered in the Fourier domain (a periodic Gaussian blur of
    ``sigma_px`` texels), so the result wraps seamlessly.
    """
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    sigma = max(sigma_px, 0.3)
    gain = np.exp(-2 * (np.pi * sigma) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    g = np.fft.irfft2(np.fft.rfft2(white) * gain[:, : n // 2 + 1], s=(n, n))
    return (g - g.mean()) / max(g.std(), 1e-9)


def texture_tile_m(mat: Material) -> float:
    """Edge length in metres of the square a material's texture covers before it repeats."""
    s = max(mat.pattern_scale, 1e-3)
    if mat.pattern in ("checker", "tiles", "wood", "stripes", "brick", "books"):
        k = max(1, round(2.0 / s))
        return k * s
    return 2.0


def material_texture(mat: Material, n: int = TEXTURE_SIZE) -> np.ndarray:
    """The material's tileable colour texture, (n, n, 3) float32 linear albedo in [0, 1].

    Axis 0 of the texture runs along the texture coordinate ``t``, axis 1 along ``s``
    (see :func:`pdcmap.data.render.texture_coordinates`); it spans :func:`texture_tile_m`
    metres per side. Results are cached (and read-only).
    """
    return _material_texture_cached(mat, int(n))


@functools.lru_cache(maxsize=1024)
def _material_texture_cached(mat: Material, n: int) -> np.ndarray:
    tex = _make_texture(mat, n)
    tex.flags.writeable = False
    return tex


def _make_texture(mat: Material, n: int) -> np.ndarray:
    rng = np.random.default_rng(mat.texture_seed)
    c1 = np.asarray(mat.color, dtype=np.float64)
    c2 = np.asarray(mat.color2 if mat.color2 is not None else mat.color, dtype=np.float64)
    tile = texture_tile_m(mat)
    k = max(1, int(round(tile / max(mat.pattern_scale, 1e-3))))  # pattern periods per tile
    t, s = np.meshgrid(np.arange(n) / n, np.arange(n) / n, indexing="ij")  # tile units 0..1
    p = mat.pattern
    px_per_m = n / tile

    def mix(w):
        return c1 * (1 - w)[..., None] + c2 * w[..., None]

    if p == "plain":
        img = c1 * (1 + 0.008 * _tileable_noise(rng, n, 24) + 0.006 * _tileable_noise(rng, n, 1.0))[..., None]
    elif p == "noise":
        fine = _tileable_noise(rng, n, max(0.4, mat.pattern_scale * px_per_m * 0.3))
        coarse = _tileable_noise(rng, n, 16)
        img = c1 * (1 + 0.10 * fine + 0.025 * coarse)[..., None]
    elif p in ("checker", "tiles"):
        cs, ct = np.floor(s * k), np.floor(t * k)
        fs, ft = s * k - cs, t * k - ct
        if p == "checker":
            img = mix(((cs + ct) % 2).astype(np.float64))
        else:
            jitter = rng.uniform(-0.05, 0.05, (k, k))[ct.astype(int) % k, cs.astype(int) % k]
            img = c1 * (1 + jitter)[..., None]
        grout = (np.minimum(np.minimum(fs, 1 - fs), np.minimum(ft, 1 - ft)) < 0.025)
        img = img * (1 + 0.03 * _tileable_noise(rng, n, 3))[..., None]
        img[grout] = img[grout] * 0.55 + 0.25
    elif p == "wood":
        row = np.floor(t * k)
        ft = t * k - row
        offsets = rng.uniform(0, 1, k)
        lengths = rng.integers(1, 4, k)
        along = (s + offsets[row.astype(int) % k]) * lengths[row.astype(int) % k]
        seam = (np.minimum(ft, 1 - ft) < 0.03) | (np.minimum(along % 1, 1 - along % 1) < 0.004)
        warp = _tileable_noise(rng, n, 6)
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (ft * 3 + 0.6 * warp) + 3 * row)
        tone = rng.uniform(-0.07, 0.07, k)[row.astype(int) % k]
        img = mix(0.6 * grain) * (1 + tone)[..., None]
        img[seam] *= 0.6
    elif p == "stripes":
        img = mix(((np.floor(s * k)) % 2).astype(np.float64))
        img = img * (1 + 0.02 * _tileable_noise(rng, n, 4))[..., None]
    elif p == "marble":
        warp = _tileable_noise(rng, n, 12) + 0.5 * _tileable_noise(rng, n, 4)
        vein = np.abs(np.sin(2 * np.pi * (s + t) * 2 + 2.5 * warp)) ** 0.25
        img = mix(1 - vein)
    elif p == "brick":
        row = np.floor(t * k * 2)
        ft = t * k * 2 - row
        shifted = s * k + 0.5 * (row % 2)
        fs = shifted - np.floor(shifted)
        mortar = (np.minimum(ft, 1 - ft) < 0.06) | (np.minimum(fs, 1 - fs) < 0.03)
        tone = rng.uniform(-0.1, 0.1, (2 * k, k))[row.astype(int) % (2 * k), np.floor(shifted).astype(int) % k]
        img = c1 * (1 + tone)[..., None]
        img[mortar] = c2
    elif p == "books":
        # Book spines: one random colour per column, dark gaps, a band across some spines.
        col = np.floor(s * k).astype(int) % k
        colours = rng.uniform(0.08, 0.85, (k, 3)) * rng.uniform(0.5, 1.0, (k, 1))
        img = colours[col].copy()
        band = (np.abs(((t * 12) % 1) - 0.5) < 0.06) & (rng.random(k) < 0.5)[col]
        img[band] = img[band] * 0.5 + 0.4
        gap = (s * k - np.floor(s * k)) < 0.08
        img[gap] *= 0.35
    elif p == "foliage":
        n1 = _tileable_noise(rng, n, max(0.5, mat.pattern_scale * px_per_m * 0.25))
        n2 = _tileable_noise(rng, n, 12)
        img = mix(np.clip(0.5 + 0.35 * n1 + 0.2 * n2, 0, 1))
    else:
        raise ValueError(f"unknown texture pattern {p!r} of material {mat.name}")
    return _srgb_to_linear(img)
