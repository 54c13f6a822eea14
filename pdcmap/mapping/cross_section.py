"""Axis-aligned cross-sections of an occupancy map as colour images.

Colours follow the paper's figures (DESIGN §3.7): blue for free space through red for
occupied space, blended linearly by the occupancy probability p = 1 / (1 + exp(-o)),
and cream where the map holds no observation.

Image convention: for a slice normal to ``z`` the columns run along +x and the rows
along -y (row 0 is the largest y), so the image looks like a map seen from above; a
slice normal to ``x`` has columns along +y and rows along -z, a slice normal to ``y``
columns along +x and rows along -z. ``extent`` is ``(u_min, u_max, v_min, v_max)`` in
metres, exactly what ``matplotlib.axes.Axes.imshow(..., extent=extent)`` expects with
its default ``origin='upper'``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from pdcmap.io_utils import write_figure_png

FREE_RGB = (38, 84, 204)  # p = 0
OCCUPIED_RGB = (214, 39, 40)  # p = 1
UNKNOWN_RGB = (250, 240, 205)  # cream: never observed

_AXES = "xyz"
# In-plane axes (columns, rows) for a slice normal to each axis.
_PLANE = {0: (1, 2), 1: (0, 2), 2: (0, 1)}


@dataclass
class CrossSection:
    """One slice of a map.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
        The coloured image (row 0 at the top, i.e. the largest in-plane v).
    extent : tuple of 4 float
        ``(u_min, u_max, v_min, v_max)`` in metres: the outer edges of the pixels.
    axis : int
        Axis normal to the slice (0 = x, 1 = y, 2 = z).
    value : float
        World coordinate (m) of the slice along ``axis``.
    log_odds : (H, W) float32
        Occupancy log-odds o sampled at the pixel centres (0 where unobserved).
    observed : (H, W) bool
        Whether each pixel centre lies in observed space.
    resolution : float
        Pixel size (m).

    Unpacks as ``rgb, extent = cross_section(...)``.
    """

    rgb: np.ndarray
    extent: tuple[float, float, float, float]
    axis: int
    value: float
    log_odds: np.ndarray
    observed: np.ndarray
    resolution: float

    def __iter__(self) -> Iterator[Any]:
        return iter((self.rgb, self.extent))

    @property
    def axis_names(self) -> tuple[str, str]:
        """Names of the image's (column, row) world axes, e.g. ``("x", "y")``."""
        u, v = _PLANE[self.axis]
        return _AXES[u], _AXES[v]

    def pixel_centres(self) -> np.ndarray:
        """World coordinates (m) of the pixel centres, shape (H, W, 3)."""
        return _pixel_centres(self.axis, self.value, self.extent, self.resolution, self.rgb.shape[:2])


def cross_section(
    occupancy_map: Any,
    axis: int | str,
    value: float,
    resolution: float | None = None,
    extent: tuple[float, float, float, float] | None = None,
) -> CrossSection:
    """Sample a map on an axis-aligned plane and colour it by occupancy.

    Parameters
    ----------
    occupancy_map : OccupancyMap
        Needs ``log_odds(points)``, ``observed(points)``, ``voxel_size`` and, for the
        default extent, ``observed_bounds()`` or else ``leaves()``, and ``origin`` and
        ``size_voxels``.
    axis : {0, 1, 2, "x", "y", "z"}
        Axis normal to the plane.
    value : float
        World coordinate (m) of the plane along ``axis``.
    resolution : float, optional
        Pixel size (m); default the map's voxel size.
    extent : (u_min, u_max, v_min, v_max), optional
        In-plane world rectangle (m); default the bounding box of the observed space
        (the whole map cube if nothing is observed). ``u_max`` and ``v_max`` are moved
        up to a whole number of pixels.

    Returns
    -------
    CrossSection
    """
    axis = _axis_index(axis)
    resolution = float(occupancy_map.voxel_size if resolution is None else resolution)
    if not resolution > 0:
        raise ValueError(f"resolution must be positive, got {resolution}")
    u, v = _PLANE[axis]
    if extent is None:
        lo, hi = _observed_box(occupancy_map)
        extent = (lo[u], hi[u], lo[v], hi[v])
    u_min, u_max, v_min, v_max = (float(e) for e in extent)
    if not (u_max > u_min and v_max > v_min):
        raise ValueError(f"extent must have u_max > u_min and v_max > v_min, got {extent}")
    width = max(1, int(np.ceil((u_max - u_min) / resolution - 1e-9)))
    height = max(1, int(np.ceil((v_max - v_min) / resolution - 1e-9)))
    extent = (u_min, u_min + width * resolution, v_min, v_min + height * resolution)

    points = _pixel_centres(axis, float(value), extent, resolution, (height, width)).reshape(-1, 3)
    log_odds = np.asarray(occupancy_map.log_odds(points), dtype=np.float32).reshape(height, width)
    observed = np.asarray(occupancy_map.observed(points), dtype=bool).reshape(height, width)
    return CrossSection(
        rgb=occupancy_colours(log_odds, observed),
        extent=extent,
        axis=axis,
        value=float(value),
        log_odds=log_odds,
        observed=observed,
        resolution=resolution,
    )


def occupancy_colours(log_odds: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Colour log-odds: blue (p = 0) to red (p = 1) by probability, cream if unobserved.

    Parameters
    ----------
    log_odds : (...) float
        Occupancy log-odds o.
    observed : (...) bool

    Returns
    -------
    (..., 3) uint8
    """
    o = np.asarray(log_odds, dtype=np.float64)
    # p = 1 / (1 + exp(-o)), written to avoid overflow for o of either sign.
    p = 0.5 * (1.0 + np.tanh(0.5 * o))
    free = np.asarray(FREE_RGB, np.float64)
    occupied = np.asarray(OCCUPIED_RGB, np.float64)
    rgb = free + p[..., None] * (occupied - free)
    rgb = np.where(np.asarray(observed, bool)[..., None], rgb, np.asarray(UNKNOWN_RGB, np.float64))
    return np.rint(rgb).astype(np.uint8)


def save_cross_section_png(
    section: CrossSection, path: str | Path, title: str | None = None, dpi: int = 150
) -> Path:
    """Render a cross-section with metric axes and a legend to a PNG, atomically.

    Parameters
    ----------
    section : CrossSection
    path : str or Path
        Destination ``.png``.
    title : str, optional
        Figure title; default names the slice, e.g. ``"z = 1.20 m"``.
    dpi : int
        Output resolution.

    Returns
    -------
    Path
        The written path.
    """
    # matplotlib is imported here, not at module top: only this writer needs it, and it
    # would make every ``import pdcmap.mapping`` several hundred ms slower.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LinearSegmentedColormap, Normalize
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    u_name, v_name = section.axis_names
    height, width = section.rgb.shape[:2]
    aspect = height / max(width, 1)
    figure = Figure(figsize=(7.0, max(2.5, min(12.0, 6.0 * aspect + 1.2))), dpi=dpi)
    FigureCanvasAgg(figure)
    ax = figure.add_subplot(1, 1, 1)
    ax.imshow(section.rgb, extent=section.extent, origin="upper", interpolation="nearest")
    ax.set_xlabel(f"{u_name} [m]")
    ax.set_ylabel(f"{v_name} [m]")
    ax.set_aspect("equal")
    ax.set_title(title if title is not None else f"{_AXES[section.axis]} = {section.value:.2f} m")
    colormap = LinearSegmentedColormap.from_list(
        "free_occupied", [np.asarray(FREE_RGB) / 255, np.asarray(OCCUPIED_RGB) / 255])
    # A colour bar as tall as the image, with the "unknown" swatch just below it.
    colorbar_axes = make_axes_locatable(ax).append_axes("right", size="3%", pad=0.12)
    colorbar = figure.colorbar(ScalarMappable(Normalize(0.0, 1.0), colormap), cax=colorbar_axes)
    colorbar.set_label("occupancy probability")
    colorbar_axes.legend(
        handles=[Patch(facecolor=np.asarray(UNKNOWN_RGB) / 255, edgecolor="0.5", label="unknown")],
        loc="upper left", bbox_to_anchor=(0.0, -0.01), fontsize="small", frameon=False,
        handlelength=1.0, borderaxespad=0.0)
    ax.set_xlim(section.extent[0], section.extent[1])
    ax.set_ylim(section.extent[2], section.extent[3])
    return write_figure_png(path, figure, bbox_inches="tight")


# --------------------------------------------------------------------------- helpers


def _axis_index(axis: int | str) -> int:
    if isinstance(axis, str) and axis.lower() in _AXES:
        return _AXES.index(axis.lower())
    if isinstance(axis, (int, np.integer)) and 0 <= int(axis) <= 2:
        return int(axis)
    raise ValueError(f"axis must be 0, 1, 2, 'x', 'y' or 'z', got {axis!r}")


def _pixel_centres(
    axis: int, value: float, extent: tuple[float, float, float, float], resolution: float, shape: tuple[int, int]
) -> np.ndarray:
    height, width = shape
    u, v = _PLANE[axis]
    u_coords = extent[0] + (np.arange(width) + 0.5) * resolution
    v_coords = extent[3] - (np.arange(height) + 0.5) * resolution  # row 0 at the top
    points = np.empty((height, width, 3), np.float64)
    points[..., axis] = value
    points[..., u] = u_coords[None, :]
    points[..., v] = v_coords[:, None]
    return points


def _observed_box(occupancy_map: Any) -> tuple[np.ndarray, np.ndarray]:
    """World bounding box (m) of the observed leaves, else of the whole map cube."""
    voxel_size = float(occupancy_map.voxel_size)
    origin = np.asarray(occupancy_map.origin, dtype=np.float64).reshape(3)
    bounds = getattr(occupancy_map, "observed_bounds", None)
    if callable(bounds):  # OccupancyMap keeps it as a summary: much cheaper than leaves()
        box = bounds()
        if box is not None:
            return (np.asarray(box[0], np.float64).reshape(3), np.asarray(box[1], np.float64).reshape(3))
    else:
        leaves = occupancy_map.leaves()
        seen = np.asarray(leaves.observed, bool).reshape(-1)
        if seen.any():
            coords = np.asarray(leaves.coords, np.int64).reshape(-1, 3)[seen]
            size = np.asarray(leaves.size, np.int64).reshape(-1)[seen]
            return (origin + coords.min(axis=0) * voxel_size,
                    origin + (coords + size[:, None]).max(axis=0) * voxel_size)
    size = np.broadcast_to(np.asarray(occupancy_map.size_voxels, np.float64), (3,))
    return origin, origin + size * voxel_size
