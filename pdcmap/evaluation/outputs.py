"""Files written from finished maps: per-frame CSV, meshes, cross-section images.

- :func:`records_csv` / :func:`write_records_csv`: the mapper's per-frame records
  (``frames.csv``);
- :func:`write_curves_csv`: the free-space curves of ``evaluate`` (``curves.csv``);
- :func:`write_map_outputs`: mesh (PLY) and cross-section figures of one map
  (``pdcmap map``);
- :func:`save_sections`: side-by-side cross-section images of several maps with a
  shared extent, and their index (``sections/`` of ``evaluate`` and ``discover``).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Iterable

import numpy as np

from pdcmap.data.frame import Sequence
from pdcmap.evaluation.results import EvaluationCurves, FrameRecord
from pdcmap.io_utils import atomic_write_text, write_image_png
from pdcmap.mapping import OccupancyMap
from pdcmap.mapping.cross_section import cross_section, save_cross_section_png
from pdcmap.mapping.mesh import write_ply

SECTIONS_DIR = "sections"


def records_csv(records: list[FrameRecord]) -> str:
    """Per-frame records as CSV text (columns frame, timestamp, track, free_m3,
    occupied_m3, integrate_ms)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["frame", "timestamp", "track", "free_m3", "occupied_m3", "integrate_ms"])
    for r in records:
        writer.writerow([r.frame, f"{r.timestamp:.6f}", r.track, f"{r.free_m3:.6f}",
                         f"{r.occupied_m3:.6f}", f"{r.integrate_ms:.2f}"])
    return buf.getvalue()


def write_records_csv(path: str | Path, records: list[FrameRecord]) -> None:
    """Write :func:`records_csv` atomically."""
    atomic_write_text(path, records_csv(records))


def write_curves_csv(path: str | Path, curves: EvaluationCurves) -> None:
    """The curves of ``evaluate`` as CSV, atomically: one row per measured frame, columns
    frame, reference_free_m3 and ``<strategy>_correct_free_m3``,
    ``<strategy>_incorrect_free_m3`` per strategy (m^3)."""
    strategies = list(curves.correct_free_m3)
    cols = ["frame", "reference_free_m3"]
    for s in strategies:
        cols += [f"{s}_correct_free_m3", f"{s}_incorrect_free_m3"]
    lines = [",".join(cols)]
    for k, f in enumerate(curves.frames):
        vals = [str(f), f"{curves.reference_free_m3[k]:.6f}"]
        for s in strategies:
            vals += [f"{curves.correct_free_m3[s][k]:.6f}", f"{curves.incorrect_free_m3[s][k]:.6f}"]
        lines.append(",".join(vals))
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_mesh(path: str | Path, mesh: tuple[np.ndarray, np.ndarray]) -> Path:
    """Write ``(vertices (V, 3), faces (F, 3))`` as a PLY file."""
    return write_ply(path, mesh[0], mesh[1])


def safe_name(name: str) -> str:
    """``name`` with every character but letters, digits, ``-`` and ``_`` replaced by
    ``_`` (a track name as a file name)."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def write_map_outputs(occupancy_map: OccupancyMap, out_dir: str | Path, sequence: Sequence | None = None,
                      section_height: float | None = None, name: str = "map") -> dict[str, Path]:
    """Mesh (PLY) and cross-sections (PNG) of a finished map.

    Cross-sections: horizontal (normal to z) at ``section_height`` (default the mean
    camera height), and vertical ones through the mean camera position along x and y.
    """
    out_dir = Path(out_dir)
    written: dict[str, Path] = {}
    vertices, faces = occupancy_map.mesh()
    written["mesh"] = write_ply(out_dir / f"{name}_mesh.ply", vertices, faces)
    if sequence is not None:
        poses = np.asarray(sequence.poses, dtype=np.float64)
        centre = poses[:, :3, 3].mean(axis=0)
    else:
        centre = np.asarray(occupancy_map.origin) + 0.5 * occupancy_map.size_voxels * occupancy_map.voxel_size
    if section_height is not None:
        centre = centre.copy()
        centre[2] = float(section_height)
    for axis in "zxy":
        idx = "xyz".index(axis)
        section = cross_section(occupancy_map, axis, float(centre[idx]))
        written[f"section_{axis}"] = save_cross_section_png(
            section, out_dir / f"{name}_section_{axis}.png")
    return written


def save_sections(maps: dict[str, OccupancyMap], out_dir: Path, axis: str, value: float, frame: int) -> dict:
    """Cross-sections of every map as ``out_dir/sections/<name>.png`` plus an index.

    Returns the index: ``{"axis", "value", "frame", "images": {name: {"file", "extent"}}}``.
    """
    sec_dir = out_dir / SECTIONS_DIR
    sec_dir.mkdir(parents=True, exist_ok=True)
    index = {"axis": axis, "value": value, "frame": int(frame), "images": {}}
    extent = common_extent(maps.values(), axis)
    for name, m in maps.items():
        rgb, extent = cross_section(m, axis, value, extent=extent)
        fname = f"{safe_name(name)}.png"
        write_image_png(sec_dir / fname, rgb)
        index["images"][name] = {"file": f"{SECTIONS_DIR}/{fname}",
                                 "extent": [float(v) for v in np.asarray(extent).ravel()]}
    atomic_write_text(sec_dir / "index.json", json.dumps(index, indent=1))
    return index


def common_extent(maps: Iterable[OccupancyMap], axis: str) -> tuple[float, float, float, float] | None:
    """In-plane box (u_min, u_max, v_min, v_max) (m) of the observed space of all maps,
    so that side-by-side cross-sections share their axes; None if nothing is observed."""
    u, v = {"x": (1, 2), "y": (0, 2), "z": (0, 1)}[axis]
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for m in maps:
        bounds = m.observed_bounds()
        if bounds is None:
            continue
        lo = np.minimum(lo, bounds[0])
        hi = np.maximum(hi, bounds[1])
    if not np.all(np.isfinite(lo)):
        return None
    return (float(lo[u]), float(hi[u]), float(lo[v]), float(hi[v]))
