"""pdcmap's own folder layout: a TUM RGB-D folder plus intrinsics and ground truth.

A layout folder holds (see ``.team/INTERFACES.md``):

- ``rgb.txt``, ``depth.txt``: TUM index files (``timestamp filename``); ``rgb/<ts>.png``
  8-bit RGB, ``depth/<ts>.png`` uint16 = metres * depth_scale (0 and 65535 = invalid);
- ``groundtruth.txt``: ``timestamp tx ty tz qx qy qz qw`` (camera-to-world), one line
  per frame at the depth timestamps;
- ``intrinsics.txt``: one line ``fx fy cx cy width height depth_scale``;
- optional ground truth: ``depth_gt.txt`` + ``depth_gt/<ts>.png`` (same depth scale),
  ``normals_gt/<ts>.png`` (uint16 x3, n = v / 65535 * 2 - 1, (0,0,0) = no surface),
  ``boundary_gt/<ts>.png`` (uint8 0/1/2), ``material/<ts>.png`` (uint16 id + 1,
  0 = none), ``hole_cause/<ts>.png`` (uint8 ``HOLE_*`` codes), ``scene.ply`` (the true
  scene mesh, world frame) and ``meta.yaml`` (free-form generator metadata).

The per-frame ground-truth images without an index file are found by the stem of the
frame's depth file. :class:`LayoutWriter` writes this layout (every file atomically);
:func:`read_layout` reads it lazily.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Iterable

import numpy as np
import yaml

from pdcmap.data.frame import Frame, Intrinsics, path_name, validate_pose
from pdcmap.data.imageio import (
    decode_normals,
    read_depth_png,
    read_uint8_png,
    read_uint16_png,
    write_depth_png,
    write_normals_png,
    write_png,
    write_rgb,
)
from pdcmap.data.poses import Trajectory, format_timestamp, read_tum_trajectory, write_tum_trajectory
from pdcmap.data.tum import (
    DEFAULT_TOLERANCE,
    FileSequence,
    FrameRecord,
    associate,
    read_index,
    read_intrinsics_file,
)
from pdcmap.errors import DataError
from pdcmap.io_utils import atomic_write_bytes, atomic_write_text, read_optional_yaml_dict

# Sub-folders of per-frame images, and the index files / single files of a layout.
IMAGE_DIRS = ("rgb", "depth", "depth_gt", "normals_gt", "boundary_gt", "material", "hole_cause")
INDEX_FILES = ("rgb.txt", "depth.txt", "depth_gt.txt", "groundtruth.txt")
LAYOUT_FILES = INDEX_FILES + ("intrinsics.txt", "scene.ply", "meta.yaml")
# Files whose presence marks a folder as a pdcmap layout rather than a plain TUM folder.
LAYOUT_MARKERS = ("depth_gt.txt", "meta.yaml", "scene.ply", "normals_gt", "boundary_gt", "material",
                  "hole_cause")


def format_intrinsics(intrinsics: Intrinsics, depth_scale: float) -> str:
    """The text of ``intrinsics.txt`` (numbers at full ``repr`` precision)."""
    i = intrinsics
    values = f"{i.fx!r} {i.fy!r} {i.cx!r} {i.cy!r} {i.width} {i.height} {float(depth_scale)!r}"
    return "# fx fy cx cy width height depth_scale\n" + values + "\n"


class LayoutWriter:
    """Writes frames in the pdcmap folder layout.

    Each image is written atomically as soon as :meth:`write` is called; the index
    files (``rgb.txt``, ``depth.txt``, ``depth_gt.txt``, ``groundtruth.txt``) are written
    atomically by :meth:`close`, so a folder whose writing was interrupted has no index
    and is never mistaken for a complete sequence. Used as a context manager it closes
    on success only.

    Parameters
    ----------
    out_dir : str or Path
    intrinsics : Intrinsics
        Camera of every frame.
    depth_scale : float
        Stored units per metre (5000 = TUM; synthetic data uses 2000).
    overwrite : bool
        Replace a layout already in ``out_dir`` (its images and index files are deleted
        first, so no stale frame survives). Without it, such a folder is an error.
    """

    def __init__(self, out_dir: str | Path, intrinsics: Intrinsics, depth_scale: float = 5000.0,
                 overwrite: bool = False):
        self.out_dir = Path(out_dir)
        if not (np.isfinite(depth_scale) and depth_scale > 0):
            raise ValueError(f"depth scale must be positive, got {depth_scale}")
        self.intrinsics = intrinsics
        self.depth_scale = float(depth_scale)
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise DataError(self.out_dir, "output path exists and is not a folder")
        existing = [n for n in LAYOUT_FILES + IMAGE_DIRS if (self.out_dir / n).exists()]
        if existing:
            if not overwrite:
                raise DataError(self.out_dir, f"already holds a sequence ({', '.join(existing[:3])} ...); "
                                              "use --overwrite (overwrite=True) to replace it")
            self._clear()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.out_dir / "intrinsics.txt", format_intrinsics(intrinsics, self.depth_scale))
        self._stamps: list[str] = []
        self._timestamps: list[float] = []
        self._poses: list[np.ndarray] = []
        self._depth_gt_stamps: list[str] = []
        self._closed = False
        self._executor: ThreadPoolExecutor | None = None

    def _pool(self) -> ThreadPoolExecutor:
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=min(7, os.cpu_count() or 1),
                                                thread_name_prefix="layout-writer")
        return self._executor

    def _shutdown(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    def _clear(self) -> None:
        for name in LAYOUT_FILES:
            p = self.out_dir / name
            if p.is_file():
                p.unlink()
        for name in IMAGE_DIRS:
            d = self.out_dir / name
            if d.is_dir():
                for f in d.glob("*.png"):
                    f.unlink()

    def __len__(self) -> int:
        return len(self._stamps)

    def write(self, frame: Frame) -> None:
        """Write every image ``frame`` carries and remember its index lines.

        Raises
        ------
        ValueError
            Images of the wrong size or type, intrinsics other than the writer's, a bad
            pose, or a timestamp not after the previous frame's.
        """
        if self._closed:
            raise ValueError(f"{self.out_dir}: the layout writer is closed")
        shape = self.intrinsics.shape
        where = f"frame {len(self)} (t={frame.timestamp})"
        if frame.depth.shape != shape:
            raise ValueError(f"{where}: depth is {frame.depth.shape}, the camera is {shape}")
        if frame.rgb.shape != shape + (3,) or frame.rgb.dtype != np.uint8:
            raise ValueError(f"{where}: rgb must be {shape + (3,)} uint8, got {frame.rgb.shape} {frame.rgb.dtype}")
        if frame.intrinsics is not None and not np.allclose(frame.intrinsics.as_tuple(), self.intrinsics.as_tuple()):
            raise ValueError(f"{where}: intrinsics {frame.intrinsics} differ from the writer's {self.intrinsics}")
        T = validate_pose(frame.T_WC, where)
        stamp = format_timestamp(frame.timestamp)
        if self._timestamps and float(stamp) <= self._timestamps[-1]:
            raise ValueError(f"{where}: timestamp {stamp} is not after the previous frame's "
                             f"{format_timestamp(self._timestamps[-1])}")
        for name, arr, channels in (("depth_gt", frame.depth_gt, 2), ("normals_gt", frame.normals_gt, 3),
                                    ("boundary_gt", frame.boundary_gt, 2), ("material", frame.material, 2),
                                    ("hole_cause", frame.hole_cause, 2)):
            if arr is not None:
                arr = np.asarray(arr)
                expected = shape if channels == 2 else shape + (3,)
                if arr.shape != expected:
                    raise ValueError(f"{where}: {name} has shape {arr.shape}, expected {expected}")
        # Convert (and so validate) every label image before writing any file.
        boundary = None if frame.boundary_gt is None else _as_uint8(frame.boundary_gt, "boundary_gt", where)
        holes = None if frame.hole_cause is None else _as_uint8(frame.hole_cause, "hole_cause", where)
        material = None
        if frame.material is not None:
            m = np.asarray(frame.material)
            if m.min(initial=0) < -1 or m.max(initial=0) >= 65535:
                raise ValueError(f"{where}: material ids must lie in [-1, 65534]")
            material = (m.astype(np.int64) + 1).astype(np.uint16)

        out = self.out_dir
        jobs = [(write_rgb, out / "rgb" / f"{stamp}.png", frame.rgb),
                (write_depth_png, out / "depth" / f"{stamp}.png", frame.depth, self.depth_scale)]
        if frame.depth_gt is not None:
            jobs.append((write_depth_png, out / "depth_gt" / f"{stamp}.png", frame.depth_gt, self.depth_scale))
        if frame.normals_gt is not None:
            jobs.append((write_normals_png, out / "normals_gt" / f"{stamp}.png", frame.normals_gt))
        for name, image in (("boundary_gt", boundary), ("material", material), ("hole_cause", holes)):
            if image is not None:
                jobs.append((write_png, out / name / f"{stamp}.png", image))
        # PNG encoding dominates (tens of ms per 640x480 image) and releases the GIL:
        # encode the frame's images in parallel.
        for future in [self._pool().submit(job[0], *job[1:]) for job in jobs]:
            future.result()
        if frame.depth_gt is not None:
            self._depth_gt_stamps.append(stamp)
        self._stamps.append(stamp)
        self._timestamps.append(float(stamp))
        self._poses.append(T)

    def write_scene_mesh(self, vertices: np.ndarray, faces: np.ndarray) -> Path:
        """Write the true scene mesh (world frame) as binary ``scene.ply``, atomically."""
        import trimesh  # here, not at the top: slow to import, and only scene meshes need it

        vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError("scene mesh faces index vertices that do not exist")
        mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
        path = self.out_dir / "scene.ply"
        atomic_write_bytes(path, mesh.export(file_type="ply", encoding="binary"))
        return path

    def write_meta(self, meta: dict) -> Path:
        """Write free-form generator metadata as ``meta.yaml``, atomically."""
        path = self.out_dir / "meta.yaml"
        atomic_write_text(path, yaml.safe_dump(_plain(meta), sort_keys=False))
        return path

    def close(self) -> None:
        """Write the index files atomically. Closing twice is harmless."""
        if self._closed:
            return
        self._shutdown()
        out = self.out_dir
        lines = [f"{s} rgb/{s}.png" for s in self._stamps]
        atomic_write_text(out / "rgb.txt", "# color images\n# timestamp filename\n" + "".join(x + "\n" for x in lines))
        lines = [f"{s} depth/{s}.png" for s in self._stamps]
        atomic_write_text(out / "depth.txt", "# depth maps\n# timestamp filename\n" + "".join(x + "\n" for x in lines))
        if self._depth_gt_stamps:
            lines = [f"{s} depth_gt/{s}.png" for s in self._depth_gt_stamps]
            atomic_write_text(out / "depth_gt.txt", "# ground-truth depth maps\n# timestamp filename\n"
                              + "".join(x + "\n" for x in lines))
        write_tum_trajectory(out / "groundtruth.txt", self._timestamps,
                             np.stack(self._poses) if self._poses else np.zeros((0, 4, 4)),
                             header="ground truth trajectory (camera-to-world)")
        self._closed = True

    def __enter__(self) -> "LayoutWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._shutdown()


def _as_uint8(arr: np.ndarray, name: str, where: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim != 2 or arr.min(initial=0) < 0 or arr.max(initial=0) > 255:
        raise ValueError(f"{where}: {name} must be (H, W) with values in 0..255")
    return arr.astype(np.uint8)


def _plain(value):
    """YAML-safe copy of metadata (numpy scalars/arrays, tuples and paths become plain)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


class LayoutSequence(FileSequence):
    """A pdcmap layout folder, read lazily (see the module docstring).

    Parameters
    ----------
    path : str or Path
    tolerance : float
        Seconds; for pairing colour, ground-truth depth and poses with the depth
        timestamps (the writer makes them identical).
    check_files : bool
        Check at opening that every indexed image exists.

    Attributes
    ----------
    depth_scale : float
    trajectory : Trajectory
    skipped_no_pose, skipped_no_rgb : int
    """

    def __init__(self, path: str | Path, tolerance: float = DEFAULT_TOLERANCE, check_files: bool = True):
        path = Path(path)
        if not path.is_dir():
            raise DataError(path, "layout folder does not exist" if not path.exists() else
                            "expected a layout folder, found a file")
        super().__init__(path, path_name(path))
        self.tolerance = float(tolerance)
        intr, self.depth_scale, dist = read_intrinsics_file(path / "intrinsics.txt")
        if any(dist):
            raise DataError(path / "intrinsics.txt", "a pdcmap layout holds undistorted images; "
                                                     "distortion coefficients are not supported")
        self._intrinsics = intr
        depth_entries = read_index(path / "depth.txt", check_files)
        rgb_entries = read_index(path / "rgb.txt", check_files)
        self.trajectory: Trajectory = read_tum_trajectory(path / "groundtruth.txt")
        gt_index = path / "depth_gt.txt"
        self._depth_gt: dict[int, Path] = {}
        gt_entries = read_index(gt_index, check_files) if gt_index.is_file() else []
        self._has_gt = gt_index.is_file()

        kept = self._pair_records(depth_entries, rgb_entries, self.trajectory, self.tolerance)
        gt_idx = associate(np.array([e.timestamp for e in depth_entries]),
                           np.array([e.timestamp for e in gt_entries]), self.tolerance)
        for record, i in enumerate(kept):
            if gt_idx[i] >= 0:
                self._depth_gt[record] = gt_entries[gt_idx[i]].path
        if not self._records:
            raise DataError(path, "the layout holds no complete frame (colour + depth + pose)")

    @property
    def has_ground_truth(self) -> bool:
        return self._has_gt

    @property
    def scene_mesh_path(self) -> Path | None:
        """``scene.ply`` if the layout has one."""
        p = self.path / "scene.ply"
        return p if p.is_file() else None

    def scene_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The true scene mesh: vertices ``(V, 3)`` float64 and faces ``(F, 3)`` int64."""
        import trimesh  # here, not at the top: slow to import, and only scene meshes need it

        p = self.scene_mesh_path
        if p is None:
            raise DataError(self.path / "scene.ply", "the layout has no scene mesh")
        try:
            mesh = trimesh.load(p, file_type="ply", process=False, force="mesh")
        except Exception as exc:  # trimesh raises assorted errors on bad files
            raise DataError(p, f"cannot read scene mesh ({exc})") from None
        return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)

    @property
    def meta(self) -> dict:
        """Contents of ``meta.yaml`` (empty if absent)."""
        return read_optional_yaml_dict(self.path / "meta.yaml")

    def _extra(self, index: int, rec: FrameRecord, frame: Frame) -> None:
        shape = self.intrinsics.shape
        stem = rec.depth_path.stem
        gt = self._depth_gt.get(index)
        if gt is not None:
            frame.depth_gt = read_depth_png(gt, self.depth_scale, shape=shape, saturation=self.saturation)
        p = self.path / "normals_gt" / f"{stem}.png"
        if p.is_file():
            frame.normals_gt = decode_normals(read_uint16_png(p, shape, "normals image", channels=3))
        p = self.path / "boundary_gt" / f"{stem}.png"
        if p.is_file():
            frame.boundary_gt = read_uint8_png(p, shape, "boundary image")
        p = self.path / "material" / f"{stem}.png"
        if p.is_file():
            frame.material = read_uint16_png(p, shape, "material image").astype(np.int32) - 1
        p = self.path / "hole_cause" / f"{stem}.png"
        if p.is_file():
            frame.hole_cause = read_uint8_png(p, shape, "hole-cause image")


def read_layout(path: str | Path, **kwargs) -> LayoutSequence:
    """Open a pdcmap layout folder lazily (see :class:`LayoutSequence`)."""
    return LayoutSequence(path, **kwargs)


def is_layout(path: str | Path) -> bool:
    """Whether ``path`` is a pdcmap layout: a TUM folder with ``intrinsics.txt`` and either
    ground-truth files or one pose per depth frame at exactly its timestamp."""
    path = Path(path)
    needed = ("rgb.txt", "depth.txt", "groundtruth.txt", "intrinsics.txt")
    if not path.is_dir() or not all((path / n).is_file() for n in needed):
        return False
    if any((path / m).exists() for m in LAYOUT_MARKERS):
        return True
    try:
        depth = [e.stamp for e in read_index(path / "depth.txt", check_files=False)]
        poses = [ln.split()[0] for ln in (path / "groundtruth.txt").read_text().splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")]
    except (DataError, OSError, UnicodeDecodeError):
        return False
    return depth == poses


def write_layout(out_dir: str | Path, frames: Iterable[Frame], intrinsics: Intrinsics,
                 depth_scale: float = 5000.0, overwrite: bool = False) -> int:
    """Write frames (e.g. any :class:`~pdcmap.data.frame.Sequence`) as a pdcmap layout.

    Returns
    -------
    int
        Number of frames written.
    """
    with LayoutWriter(out_dir, intrinsics, depth_scale=depth_scale, overwrite=overwrite) as writer:
        for frame in frames:
            writer.write(frame)
    return len(writer)
