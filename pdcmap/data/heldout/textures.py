"""The held-out style's own procedural textures (none shared with the training generator).

Patterns (``HeldoutMaterial.texture``), each tileable over a square of
:func:`heldout_tile_m` metres and sized by the material's ``pattern_scale`` (metres):

=============== ===============================================================================
``mottled``     plaster / paint with low-frequency blotches and faint trowel streaks
``terrazzo``    stone chips of two or three colours in a binder
``hexagon``     hexagonal tiles with grout joints (``pattern_scale`` = tile width)
``basketweave`` parquet blocks of three planks, alternately turned (``pattern_scale`` = block)
``formwork``    board-formed concrete panels with tie holes (``pattern_scale`` = panel height)
``corrugated``  corrugated sheet: sinusoidal shading bands with streaks of dirt
``slats``       vertical timber slats with dark gaps (``pattern_scale`` = slat pitch)
``grid``        suspended-ceiling tiles in a thin grid (``pattern_scale`` = tile size)
``carpet_tiles`` carpet squares laid quarter-turned (``pattern_scale`` = tile size)
``speckle``     rubber / vinyl flooring with sparse coloured flecks
``facade``      a building front with rows of windows (seen through windows)
``canvas``      abstract paintings: overlapping soft colour fields
=============== ===============================================================================

Textures are generated on a 256 x 256 texel grid (the renderer's bilinear lookup),
seeded by the material, and kept band-limited (smooth edges, fine detail in low
contrast) so that surfaces 10-20 m away do not alias into noise.
"""

from __future__ import annotations

import functools

import numpy as np

from pdcmap.data.scenes import TEXTURE_SIZE

# Tile edge in pattern periods (the tile must hold a whole number of them).
_PERIODIC = {"hexagon": 4, "basketweave": 2, "formwork": 2, "corrugated": 16, "slats": 12, "grid": 3,
             "carpet_tiles": 4}
_FREE_TILE_M = {"mottled": 3.0, "terrazzo": 1.0, "speckle": 1.5, "facade": 12.0, "canvas": 1.5}


def heldout_tile_m(texture: str, scale: float) -> float:
    """Edge length in metres of the square one texture covers before it repeats."""
    if texture in _PERIODIC:
        return _PERIODIC[texture] * max(float(scale), 1e-3)
    if texture in _FREE_TILE_M:
        return _FREE_TILE_M[texture]
    raise ValueError(f"unknown held-out texture {texture!r}")


def heldout_texture(texture: str, color, color2, scale: float, seed: int, n: int = TEXTURE_SIZE) -> np.ndarray:
    """The tileable colour texture, (n, n, 3) float32 linear albedo in [0, 1] (cached, read-only).

    Axis 0 runs along the renderer's texture coordinate ``t``, axis 1 along ``s``.
    """
    c2 = tuple(color2) if color2 is not None else tuple(color)
    return _cached(texture, tuple(float(c) for c in color), tuple(float(c) for c in c2), float(scale), int(seed),
                   int(n))


@functools.lru_cache(maxsize=512)
def _cached(texture, color, color2, scale, seed, n) -> np.ndarray:
    img = _make(texture, np.asarray(color), np.asarray(color2), scale, np.random.default_rng(seed), n)
    # The style's colours are authored in sRGB; gamma 2.4 (not the training code's 2.2 table).
    out = np.power(np.clip(img, 0.0, 1.0), 2.4).astype(np.float32)
    out.flags.writeable = False
    return out


def _smooth_noise(rng: np.random.Generator, n: int, period_px: float) -> np.ndarray:
    """Tileable band-pass noise (unit std): white noise through a ring filter around
    frequency ``1 / period_px``, so it has no fine grain to alias."""
    f = np.fft.fftfreq(n)
    r = np.sqrt(f[:, None] ** 2 + f[None, : n // 2 + 1] ** 2)
    f0 = 1.0 / max(period_px, 2.0)
    gain = np.exp(-0.5 * ((r - f0) / (0.6 * f0)) ** 2) * (r > 0)
    spec = (rng.standard_normal((n, n // 2 + 1)) + 1j * rng.standard_normal((n, n // 2 + 1))) * gain
    g = np.fft.irfft2(spec, s=(n, n))
    return (g - g.mean()) / max(g.std(), 1e-9)


def _soft_step(x: np.ndarray, width: float) -> np.ndarray:
    """0 below ``-width``, 1 above ``width``, smooth in between (anti-aliased edges)."""
    t = np.clip(0.5 + x / (2 * max(width, 1e-6)), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _mix(c1, c2, w):
    return c1 * (1 - w)[..., None] + c2 * w[..., None]


def _make(p: str, c1: np.ndarray, c2: np.ndarray, scale: float, rng: np.random.Generator, n: int) -> np.ndarray:
    tile = heldout_tile_m(p, scale)
    px = n / tile  # texels per metre
    t, s = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n, indexing="ij")  # tile units
    k = _PERIODIC.get(p, 1)
    if p == "mottled":
        blot = _smooth_noise(rng, n, 1.2 * px)
        img = c1 * (1 + 0.035 * blot + 0.012 * _smooth_noise(rng, n, 0.3 * px))[..., None]
        return _mix(img, c2, np.clip(0.25 * (blot - 1.2), 0, 0.25))
    if p == "terrazzo":
        img = c1 * (1 + 0.03 * _smooth_noise(rng, n, 0.2 * px))[..., None]
        chips = rng.uniform(0, 1, (int(600 * tile * tile), 2))
        colours = [c2, np.clip(c1 * 0.55, 0, 1), np.clip(0.5 * (c1 + c2) + 0.12, 0, 1)]
        yy, xx = (np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n
        for (cy, cx) in chips:
            r = rng.uniform(0.006, 0.02) / tile  # chip radius in tile units
            col = colours[int(rng.integers(len(colours)))]
            dy = (yy - cy + 0.5) % 1 - 0.5
            dx = (xx - cx + 0.5) % 1 - 0.5
            rows, cols = np.flatnonzero(np.abs(dy) < 1.6 * r), np.flatnonzero(np.abs(dx) < 1.6 * r)
            if not len(rows) or not len(cols):
                continue
            d = np.sqrt(dy[rows][:, None] ** 2 + (dx[cols][None, :] * rng.uniform(0.7, 1.3)) ** 2)
            w = _soft_step(r - d, 1.0 / n) * 0.85
            sub = img[np.ix_(rows, cols)]
            img[np.ix_(rows, cols)] = sub * (1 - w[..., None]) + col * w[..., None]
        return img
    if p == "hexagon":
        # Pointy hexagons of width 1 in "cell" units; k cells across, k * sqrt(3)/... per tile.
        x, y = s * k, t * k
        # Axial coordinates on a grid squashed to tile exactly (slightly irregular hexagons).
        q = x - y / 2
        r_ = y
        cube = np.stack([q, r_, -q - r_], axis=-1)
        rnd = np.round(cube)
        diff = np.abs(rnd - cube)
        big = np.argmax(diff, axis=-1)
        for ax in range(3):
            m = big == ax
            others = [o for o in range(3) if o != ax]
            rnd[..., ax][m] = -(rnd[..., others[0]][m] + rnd[..., others[1]][m])
        edge = 1 - 2 * diff.max(axis=-1)  # 1 at a centre, towards 0 at an edge
        # Cell id periodic over the tile (q shifts by -k/2 when r shifts by k).
        qi, ri = rnd[..., 0].astype(int), rnd[..., 1].astype(int)
        cell = ((2 * qi + ri) % (2 * k)) * k + ri % k
        tone = rng.uniform(-0.06, 0.06, 2 * k * k)[cell]
        img = c1 * (1 + tone)[..., None]
        grout = 1 - _soft_step(edge - 0.12, 0.08)
        return _mix(img, c2, 0.6 * grout)
    if p == "basketweave":
        # Square blocks of three planks, alternately along s and along t.
        bs, bt = np.floor(s * k).astype(int), np.floor(t * k).astype(int)
        fs, ft = (s * k) % 1, (t * k) % 1
        along_s = (bs + bt) % 2 == 0
        across = np.where(along_s, ft, fs) * 3
        along = np.where(along_s, fs, ft)
        plank = np.floor(across).astype(int)
        fa = across % 1
        idx = ((bs % k) * k + bt % k) * 3 + plank
        tone = rng.uniform(-0.08, 0.08, 3 * k * k)[idx]
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (fa * 2 + 0.15 * along))
        img = _mix(c1, c2, 0.35 * grain) * (1 + tone)[..., None]
        d_seam = np.minimum(np.minimum(fa, 1 - fa) / 3, np.minimum(np.minimum(fs, 1 - fs), np.minimum(ft, 1 - ft)))
        seam = 1 - _soft_step(d_seam * scale - 0.002, 0.0015)
        return img * (1 - 0.45 * seam)[..., None]
    if p == "formwork":
        rows, cols = t * k, s * k / 2  # panels twice as wide as high
        fr, fc = rows % 1, cols % 1
        joint = 1 - _soft_step(np.minimum(np.minimum(fr, 1 - fr), np.minimum(fc, 1 - fc) * 2) - 0.01, 0.006)
        pid = (np.floor(rows).astype(int) % k) * 2 + (np.floor(cols).astype(int) % 2)
        tone = rng.uniform(-0.06, 0.06, 2 * k)[pid]
        board = 0.02 * np.sin(2 * np.pi * fr * 6 + 0.8 * _smooth_noise(rng, n, 0.3 * px))
        img = c1 * (1 + tone + board + 0.03 * _smooth_noise(rng, n, 0.5 * px))[..., None]
        holes = np.zeros_like(s)
        for hr in (0.25, 0.75):
            for hc in (0.2, 0.5, 0.8):
                d = np.sqrt(((fr - hr) * scale) ** 2 + ((fc - hc) * 2 * scale) ** 2)  # metres
                holes = np.maximum(holes, _soft_step(0.016 - d, 0.006))
        img = _mix(img, c2, 0.7 * holes)
        return img * (1 - 0.35 * joint)[..., None]
    if p == "corrugated":
        wave = np.cos(2 * np.pi * s * k)
        streak = _smooth_noise(rng, n, 0.6 * px)
        dirt = np.clip(0.5 + 0.4 * np.repeat(streak.mean(axis=0, keepdims=True), n, 0) + 0.2 * streak, 0, 1)
        img = c1 * (0.92 + 0.08 * wave)[..., None]
        return _mix(img, c2, 0.3 * dirt)
    if p == "slats":
        f = (s * k) % 1
        gap = 1 - _soft_step(np.minimum(f, 1 - f) - 0.09, 0.05)
        sid = np.floor(s * k).astype(int) % k
        tone = rng.uniform(-0.1, 0.1, k)[sid]
        grain = 0.5 + 0.5 * _smooth_noise(rng, n, 0.4 * px).clip(-1, 1)
        img = _mix(c1, c2, 0.2 * grain) * (1 + tone)[..., None]
        return img * (1 - 0.3 * gap)[..., None]
    if p == "grid":
        fs, ft = (s * k) % 1, (t * k) % 1
        line = 0.6 * (1 - _soft_step(np.minimum(np.minimum(fs, 1 - fs), np.minimum(ft, 1 - ft)) - 0.012, 0.01))
        tid = (np.floor(s * k).astype(int) % k) * k + np.floor(t * k).astype(int) % k
        tone = rng.uniform(-0.025, 0.025, k * k)[tid]
        img = c1 * (1 + tone + 0.015 * _smooth_noise(rng, n, 0.1 * px))[..., None]
        return _mix(img, c2, line)
    if p == "carpet_tiles":
        cs, ct = np.floor(s * k).astype(int), np.floor(t * k).astype(int)
        fs, ft = (s * k) % 1, (t * k) % 1
        turned = (cs + ct) % 2 == 1
        rib = np.where(turned, np.sin(2 * np.pi * fs * 10), np.sin(2 * np.pi * ft * 10))
        tone = rng.uniform(-0.05, 0.05, k * k)[(cs % k) * k + ct % k]
        img = c1 * (1 + 0.04 * rib + tone)[..., None]
        seam = 1 - _soft_step(np.minimum(np.minimum(fs, 1 - fs), np.minimum(ft, 1 - ft)) - 0.008, 0.004)
        return _mix(img, c2, 0.4 * seam)
    if p == "speckle":
        img = c1 * (1 + 0.03 * _smooth_noise(rng, n, 0.3 * px))[..., None]
        m = _smooth_noise(rng, n, 3.0)
        flecks = _soft_step(m - 2.2, 0.25)
        return _mix(img, c2, 0.6 * flecks)
    if p == "facade":
        # Window rows every 3 m, columns every 2.4 m (a 12 m tile holds 4 x 5): a lit building front.
        rows, cols = t * tile / 3.0, s * tile / 2.4
        fr, fc = rows % 1, cols % 1
        win = _soft_step(0.3 - np.abs(fr - 0.55), 0.01) * _soft_step(0.3 - np.abs(fc - 0.5), 0.01)
        lit = rng.random(20)[(np.floor(rows).astype(int) % 4) * 5 + np.floor(cols).astype(int) % 5]
        glass = np.where(lit[..., None] > 0.6, np.array([0.95, 0.85, 0.55]), c2)
        img = c1 * (1 + 0.04 * _smooth_noise(rng, n, 0.4 * px))[..., None]
        return img * (1 - win)[..., None] + glass * win[..., None]
    if p == "canvas":
        img = np.repeat(np.repeat(c1[None, None, :], n, 0), n, 1).astype(np.float64)
        for _ in range(4):
            col = rng.uniform(0.1, 0.95, 3)
            field = _soft_step(_smooth_noise(rng, n, rng.uniform(0.3, 0.8) * px) - rng.uniform(0.2, 1.0), 0.15)
            img = img * (1 - field[..., None]) + col * field[..., None]
        return img
    raise ValueError(f"unknown held-out texture {p!r}")
