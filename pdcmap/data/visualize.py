"""Panels of images for looking at frames: colour, depth with a scale bar, normals, labels.

A panel is a list of :class:`Tile` objects drawn side by side by :func:`draw_panel`
(matplotlib, Agg, no display needed). :func:`frame_tiles` makes the tiles of one frame
(RGB, raw depth, ground-truth depth, normals, boundaries, hole causes); other panels —
e.g. a completion panel with completed depth, sigma, |error| and |error| / sigma — are
the same call with more tiles (:func:`depth_tile`, :func:`scalar_tile`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pdcmap.data.frame import BOUNDARY_CREASE, BOUNDARY_OCCLUSION, HOLE_CAUSES, Frame
from pdcmap.io_utils import write_figure

# Colours of the hole causes (RGB 0..1), keyed by HOLE_* code.
HOLE_COLOURS = {
    1: (0.35, 0.35, 0.9),  # range
    2: (0.95, 0.3, 0.3),  # material
    3: (0.95, 0.75, 0.2),  # grazing
    4: (0.6, 0.3, 0.8),  # shadow
    5: (0.3, 0.85, 0.85),  # edge
    6: (0.4, 0.4, 0.4),  # no surface
}


@dataclass
class Tile:
    """One image of a panel.

    Attributes
    ----------
    title : str
    image : ndarray
        (H, W, 3) uint8 or float RGB for ``kind='rgb'``; (H, W) values otherwise.
    kind : str
        ``rgb`` (shown as is), ``scalar`` (colour-mapped with a scale bar; NaN shown
        black), or ``labels`` (integer codes coloured by ``labels``, with a legend).
    cmap : str
        Matplotlib colour map of a scalar tile.
    vmin, vmax : float, optional
        Colour range of a scalar tile.
    unit : str
        Label of the scale bar.
    labels : dict
        ``code -> (name, (r, g, b))`` of a label tile.
    """

    title: str
    image: np.ndarray
    kind: str = "rgb"
    cmap: str = "turbo"
    vmin: float | None = None
    vmax: float | None = None
    unit: str = ""
    labels: dict = field(default_factory=dict)


def depth_range(*depths: np.ndarray, hi_percentile: float = 99.5) -> tuple[float, float]:
    """A shared colour range ``(0, vmax)`` in metres for depth images (0/NaN ignored)."""
    vals = [np.asarray(d, dtype=np.float64) for d in depths if d is not None]
    vals = [v[np.isfinite(v) & (v > 0)] for v in vals]
    vals = np.concatenate(vals) if vals else np.zeros(0)
    if vals.size == 0:
        return 0.0, 1.0
    return 0.0, float(max(np.percentile(vals, hi_percentile), 0.5))


def depth_tile(title: str, depth: np.ndarray, vmin: float = 0.0, vmax: float | None = None,
               cmap: str = "turbo", unit: str = "m", show_missing: bool = True) -> Tile:
    """A depth image in metres, invalid pixels (0/NaN) in black, with a scale bar."""
    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    if vmax is None:
        vmax = depth_range(d)[1]
    if show_missing:
        title = f"{title} ({100 * (1 - valid.mean()):.0f} % missing)"
    return Tile(title, np.where(valid, d, np.nan), "scalar", cmap, vmin, vmax, unit)


def scalar_tile(title: str, image: np.ndarray, cmap: str = "magma", vmin: float | None = None,
                vmax: float | None = None, unit: str = "") -> Tile:
    """Any scalar image (sigma, |error|, ratios), colour-mapped with a scale bar."""
    return Tile(title, np.asarray(image, dtype=np.float32), "scalar", cmap, vmin, vmax, unit)


def normals_rgb(normals: np.ndarray) -> np.ndarray:
    """Camera-frame unit normals as colours ``(n + 1) / 2``, black where (0, 0, 0); (H, W, 3) uint8."""
    n = np.asarray(normals, dtype=np.float32)
    none = ~np.any(n != 0, axis=-1)
    rgb = np.clip((n + 1) * 0.5, 0, 1)
    rgb[none] = 0
    return np.round(rgb * 255).astype(np.uint8)


def boundary_rgb(boundary: np.ndarray, background: np.ndarray | None = None) -> np.ndarray:
    """Occlusion edges red, creases yellow over a dimmed ``background`` (H, W, 3) uint8."""
    b = np.asarray(boundary)
    if background is None:
        out = np.zeros(b.shape + (3,), dtype=np.uint8)
    else:
        out = (np.asarray(background, dtype=np.float32) * 0.35).astype(np.uint8)
    out[b == BOUNDARY_CREASE] = (255, 210, 0)
    out[b == BOUNDARY_OCCLUSION] = (255, 40, 40)
    return out


def frame_tiles(frame: Frame, vmax: float | None = None) -> list[Tile]:
    """The tiles of one frame: RGB, raw depth, and whatever ground truth it carries.

    Parameters
    ----------
    frame : Frame
    vmax : float, optional
        Upper end of the depth colour scale (default: shared by raw and ground truth).
    """
    if vmax is None:
        vmax = depth_range(frame.depth, frame.depth_gt)[1]
    tiles = [Tile("RGB", np.asarray(frame.rgb)), depth_tile("raw depth [m]", frame.depth, 0.0, vmax)]
    if frame.depth_gt is not None:
        tiles.append(depth_tile("ground-truth depth [m]", frame.depth_gt, 0.0, vmax, show_missing=False))
    if frame.normals_gt is not None:
        tiles.append(Tile("normals (camera frame)", normals_rgb(frame.normals_gt)))
    if frame.boundary_gt is not None:
        tiles.append(Tile("boundaries (red occlusion, yellow crease)", boundary_rgb(frame.boundary_gt, frame.rgb)))
    if frame.hole_cause is not None:
        labels = {c: (HOLE_CAUSES[c], HOLE_COLOURS[c]) for c in HOLE_CAUSES}
        tiles.append(Tile("hole causes", np.asarray(frame.hole_cause), "labels", labels=labels))
    return tiles


def completion_tiles(frame: Frame, completed: np.ndarray, sigma: np.ndarray) -> list[Tile]:
    """Tiles of a completion: RGB, raw, completed, ground truth, sigma, |error|, |error| / sigma."""
    vmax = depth_range(frame.depth, completed, frame.depth_gt)[1]
    tiles = [Tile("RGB", np.asarray(frame.rgb)), depth_tile("raw depth [m]", frame.depth, 0.0, vmax),
             depth_tile("completed depth [m]", completed, 0.0, vmax)]
    sig = np.asarray(sigma, dtype=np.float32)
    ok_c = np.isfinite(completed) & (completed > 0)
    if frame.depth_gt is not None:
        gt = np.asarray(frame.depth_gt, dtype=np.float32)
        tiles.append(depth_tile("ground-truth depth [m]", gt, 0.0, vmax, show_missing=False))
    sig_v = np.where(ok_c & (sig > 0), sig, np.nan)
    tiles.append(scalar_tile("sigma [m]", sig_v, "magma", 0.0, _finite_percentile(sig_v, 99), "m"))
    if frame.depth_gt is not None:
        both = ok_c & (gt > 0)
        err = np.where(both, np.abs(completed - gt), np.nan)
        tiles.append(scalar_tile("|error| [m]", err, "inferno", 0.0, _finite_percentile(err, 99), "m"))
        tiles.append(scalar_tile("|error| / sigma", err / sig_v, "RdYlGn_r", 0.0, 3.0))
    return tiles


def _finite_percentile(a: np.ndarray, q: float) -> float:
    v = a[np.isfinite(a)]
    return float(np.percentile(v, q)) if v.size and np.percentile(v, q) > 0 else 1.0


def draw_panel(tiles: list[Tile], path: str | Path | None = None, title: str | None = None,
               ncols: int | None = None, tile_width_in: float = 3.4, dpi: int = 100):
    """Draw tiles side by side (rows of ``ncols``); optionally save it (atomically).

    Parameters
    ----------
    tiles : list of Tile
    path : str or Path, optional
        Where to save it: PNG or JPEG by its suffix (``.png``, ``.jpg``, ``.jpeg``).
    title : str, optional
    ncols : int, optional
        Tiles per row (default: up to 4).
    tile_width_in : float
        Width of one tile in inches.
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    # Imported here, not at the top: matplotlib is slow to import and only panels need it.
    import matplotlib
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    if not tiles:
        raise ValueError("a panel needs at least one tile")
    ncols = ncols or min(4, len(tiles))
    nrows = int(np.ceil(len(tiles) / ncols))
    h, w = np.asarray(tiles[0].image).shape[:2]
    fig = Figure(figsize=(ncols * tile_width_in, nrows * (tile_width_in * h / w + 0.55) + (0.4 if title else 0)),
                 dpi=dpi, layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_frame_on(False)
    for ax, tile in zip(axes, tiles):
        ax.set_title(tile.title, fontsize=8)
        img = np.asarray(tile.image)
        if tile.kind == "rgb":
            # Area-averaged when shrunk, so one-pixel lines (boundaries) stay visible.
            ax.imshow(img, interpolation="antialiased")
        elif tile.kind == "scalar":
            cm = matplotlib.colormaps[tile.cmap].with_extremes(bad="black")
            im = ax.imshow(np.ma.masked_invalid(img), cmap=cm, vmin=tile.vmin, vmax=tile.vmax,
                           interpolation="nearest")
            bar = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
            bar.ax.tick_params(labelsize=7)
            if tile.unit:
                bar.set_label(tile.unit, fontsize=7)
        elif tile.kind == "labels":
            rgb = np.zeros(img.shape + (3,), dtype=np.float32)
            present = []
            for code, (name, colour) in tile.labels.items():
                mask = img == code
                if mask.any():
                    rgb[mask] = colour
                    present.append(Patch(color=colour, label=f"{name} {100 * mask.mean():.1f} %"))
            ax.imshow(rgb, interpolation="nearest")
            if present:
                ax.legend(handles=present, fontsize=6, loc="lower left", framealpha=0.8, handlelength=1)
        else:
            raise ValueError(f"unknown tile kind {tile.kind!r}")
    if title:
        fig.suptitle(title, fontsize=10)
    if path is not None:
        write_figure(path, fig, dpi=dpi)
    return fig
