"""The completion panel of ``pdcmap show``: one frame's completion at a glance.

Eight tiles: RGB, raw depth, completed depth, ground-truth depth (one colour scale for
the three depths; black = no value), sigma, |error|, |error| / sigma, and a histogram of
error / sigma against the standard normal (a calibrated sigma matches it). Without
ground truth (real data) the error tiles say so.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pdcmap.completion.metrics import valid_depth
from pdcmap.io_utils import write_figure


def _masked(image: np.ndarray, valid: np.ndarray) -> np.ma.MaskedArray:
    return np.ma.masked_array(np.asarray(image, dtype=np.float32), mask=~valid)


def _range(values: np.ndarray, lo: float = 1.0, hi: float = 99.0) -> tuple[float, float]:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return 0.0, 1.0
    a, b = np.percentile(values, [lo, hi])
    return float(a), float(b if b > a else a + 1e-3)


def completion_panel(
    rgb: np.ndarray,
    raw: np.ndarray,
    completed: np.ndarray,
    gt: np.ndarray | None,
    sigma: np.ndarray,
    title: str | None = None,
    path: str | Path | None = None,
    dpi: int = 100,
):
    """Draw the completion panel of one frame.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) uint8
    raw, completed : ndarray, (H, W) float
        Raw and completed depth in metres (0 or NaN = no value).
    gt : ndarray, (H, W) float, or None
        Ground-truth depth in metres (None for real data).
    sigma : ndarray, (H, W) float
        Predicted standard deviation in metres.
    title : str, optional
        Figure title (e.g. sequence, frame and method); hole-pixel RMSE is appended
        when there is ground truth.
    path : str or Path, optional
        Also write the figure there (atomically), as PNG or JPEG by its suffix
        (``.png``, ``.jpg``, ``.jpeg``).
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    raw = np.asarray(raw, dtype=np.float32)
    completed = np.asarray(completed, dtype=np.float32)
    sigma = np.asarray(sigma, dtype=np.float32)
    shape = raw.shape
    for name, arr in (("rgb", np.asarray(rgb)[..., 0]), ("completed", completed), ("sigma", sigma)) + (
            (("gt", np.asarray(gt)),) if gt is not None else ()):
        if arr.shape != shape:
            raise ValueError(f"{name} has shape {arr.shape}, the raw depth {shape}")
    raw_ok, comp_ok = valid_depth(raw), valid_depth(completed)
    sig_ok = comp_ok & np.isfinite(sigma) & (sigma > 0)
    gt_ok = valid_depth(gt) if gt is not None else np.zeros(shape, bool)
    depth_values = np.concatenate([raw[raw_ok], completed[comp_ok]] + ([np.asarray(gt)[gt_ok]] if gt is not None else []))
    dmin, dmax = _range(depth_values)

    h, w = shape
    fig = Figure(figsize=(4 * 3.2, 2 * 3.2 * h / w + 0.8), dpi=dpi)
    axes = fig.subplots(2, 4).ravel()
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])

    def show(ax, image, label, cmap, vmin=None, vmax=None, bar=True):
        cm = matplotlib.colormaps[cmap].with_extremes(bad="black")
        im = ax.imshow(image, cmap=cm, vmin=vmin, vmax=vmax, interpolation="nearest")
        ax.set_title(label, fontsize=9)
        if bar:
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=7)

    axes[0].imshow(np.asarray(rgb, dtype=np.uint8))
    axes[0].set_title("RGB", fontsize=9)
    show(axes[1], _masked(raw, raw_ok), f"raw depth [m] ({100 * (1 - raw_ok.mean()):.0f} % missing)", "turbo",
         dmin, dmax)
    show(axes[2], _masked(completed, comp_ok), "completed depth [m]", "turbo", dmin, dmax)
    if gt is not None:
        show(axes[3], _masked(gt, gt_ok), "ground-truth depth [m]", "turbo", dmin, dmax)
    else:
        axes[3].text(0.5, 0.5, "no ground truth", ha="center", va="center", transform=axes[3].transAxes)
        axes[3].set_title("ground-truth depth", fontsize=9)
    smin, smax = _range(sigma[sig_ok], 0.0, 99.0)
    show(axes[4], _masked(sigma, sig_ok), "sigma [m]", "magma", 0.0, smax)

    suffix = ""
    if gt is not None:
        both = gt_ok & comp_ok
        err = np.where(both, completed - np.asarray(gt, dtype=np.float32), np.nan)
        abs_err = np.abs(err)
        _, emax = _range(abs_err[both], 0.0, 99.0)
        show(axes[5], _masked(abs_err, both), "|error| [m]", "inferno", 0.0, emax)
        z = np.where(both & sig_ok, abs_err / np.where(sig_ok, sigma, 1.0), np.nan)
        show(axes[6], _masked(z, both & sig_ok), "|error| / sigma", "RdYlGn_r", 0.0, 3.0)
        ax = axes[7]
        zs = (err / np.where(sig_ok, sigma, 1.0))[both & sig_ok]
        zs = zs[np.isfinite(zs)]
        if zs.size:
            bins = np.linspace(-4, 4, 41)
            ax.hist(np.clip(zs, -4, 4), bins=bins, density=True, color="C0", alpha=0.7, label="error / sigma")
            x = np.linspace(-4, 4, 200)
            ax.plot(x, np.exp(-0.5 * x**2) / np.sqrt(2 * np.pi), "k--", lw=1, label="N(0, 1)")
            within = np.mean(np.abs(zs) <= 1.0)
            ax.set_title(f"calibration: {100 * within:.0f} % within 1 sigma", fontsize=9)
            ax.legend(fontsize=7)
            ax.set_xticks([-3, 0, 3])
        holes = ~raw_ok & gt_ok & comp_ok
        if holes.any():
            suffix = f" — hole RMSE {np.sqrt(np.mean(err[holes] ** 2)):.3f} m over {int(holes.sum())} px"
    else:
        for ax, label in zip(axes[5:], ("|error|", "|error| / sigma", "calibration")):
            ax.text(0.5, 0.5, "no ground truth", ha="center", va="center", transform=ax.transAxes)
            ax.set_title(label, fontsize=9)
    if title or suffix:
        fig.suptitle((title or "") + suffix, fontsize=10)
    fig.tight_layout()
    if path is not None:
        write_figure(path, fig)
    return fig


def figure_rgb(fig) -> np.ndarray:
    """The figure rendered as an ``(H, W, 3) uint8`` image (for composing views)."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
