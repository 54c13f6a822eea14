"""TUM RGB-D sequences (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``).

Each depth image becomes one frame at the depth timestamp: the colour image with the
nearest timestamp within ``tolerance`` (default 0.02 s) is paired with it, and the pose
is interpolated (linear translation, slerp rotation) from ``groundtruth.txt`` at the
depth timestamp. Depth frames without a colour image or a pose within the tolerance are
skipped with one :class:`~pdcmap.data.imageio.DataWarning`; the counts are kept in
``seq.skipped_no_rgb`` and ``seq.skipped_no_pose``.

Intrinsics: the published calibration of the Freiburg 1/2/3 colour cameras (recognised
from the folder name, e.g. ``rgbd_dataset_freiburg3_teddy``) unless an
``intrinsics.txt`` file (``fx fy cx cy width height depth_scale [k1 k2 p1 p2 k3]``) or
the ``intrinsics`` argument overrides them. Freiburg 1 and 2 images are distributed
with lens distortion: by default they are undistorted with the published coefficients
(OpenCV remap; depth by nearest neighbour), or, with ``undistort=False``, read as they
are with a warning.

Images are read only when a frame is asked for; opening a sequence reads the text files
and checks that every listed image file exists.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdcmap.data.frame import Frame, Intrinsics, Sequence, path_name
from pdcmap.data.imageio import (
    DataWarning,
    SaturatedDepthWarner,
    Undistorter,
    check_depth_scale,
    read_depth_png,
    read_rgb,
)
from pdcmap.data.poses import Trajectory, read_tum_trajectory
from pdcmap.errors import DataError
from pdcmap.io_utils import read_text

TUM_DEPTH_SCALE = 5000.0
DEFAULT_TOLERANCE = 0.02


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with optional OpenCV distortion ``(k1, k2, p1, p2, k3)``."""

    intrinsics: Intrinsics
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def is_distorted(self) -> bool:
        return any(abs(d) > 0 for d in self.distortion)


# The TUM RGB-D colour-camera calibrations (vision.in.tum.de, "file formats"); depth is
# registered to the colour camera. Freiburg 3 images are already undistorted.
TUM_CAMERAS: dict[str, CameraModel] = {
    "fr1": CameraModel(Intrinsics(517.3, 516.5, 318.6, 255.3, 640, 480),
                       (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "fr2": CameraModel(Intrinsics(520.9, 521.0, 325.1, 249.7, 640, 480),
                       (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "fr3": CameraModel(Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480)),
}
# What TUM recommends when the camera is unknown (the ROS OpenNI default).
TUM_DEFAULT_CAMERA = CameraModel(Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480))


# ------------------------------------------------------------------------ text files
@dataclass(frozen=True)
class IndexEntry:
    """One line of a TUM index file (``rgb.txt``, ``depth.txt``)."""

    timestamp: float
    path: Path  # absolute
    line: int
    stamp: str  # the timestamp as written (file stems are keyed by it)


def read_index(index_path: str | Path, check_files: bool = True) -> list[IndexEntry]:
    """Read a TUM index file (``timestamp filename`` per line, ``#`` comments).

    Parameters
    ----------
    index_path : str or Path
    check_files : bool
        Verify that every listed file exists.

    Raises
    ------
    DataError
        Missing index, a malformed line, a listed file that does not exist, or
        timestamps that are not increasing.
    """
    index_path = Path(index_path)
    text = read_text(index_path, "index file")
    root = index_path.parent
    entries: list[IndexEntry] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) < 2:
            raise DataError(index_path, f"line {lineno}: expected 'timestamp filename', found {line!r}")
        try:
            t = float(fields[0])
        except ValueError:
            raise DataError(index_path, f"line {lineno}: timestamp {fields[0]!r} is not a number") from None
        if not np.isfinite(t):
            raise DataError(index_path, f"line {lineno}: timestamp is not finite")
        path = root / fields[1]
        if check_files and not _is_file(path):
            raise DataError(path, f"listed in {index_path.name} (line {lineno}) but the file does not exist")
        if entries and t <= entries[-1].timestamp:
            raise DataError(index_path, f"line {lineno}: timestamp {fields[0]} is not greater than the "
                                        f"previous one ({entries[-1].stamp})")
        entries.append(IndexEntry(t, path, lineno, fields[0]))
    return entries


def _is_file(path: Path) -> bool:
    """``path.is_file()``, with a DataError when a folder above it may not be read."""
    try:
        return path.is_file()
    except PermissionError:
        raise DataError(path.parent, f"permission denied: cannot look into the folder of {path.name}") from None


def associate(query: np.ndarray, reference: np.ndarray, tolerance: float) -> np.ndarray:
    """Index of the nearest ``reference`` time for each ``query`` time, -1 if > ``tolerance``.

    Parameters
    ----------
    query : (N,) float
    reference : (M,) float, sorted
    tolerance : float
        Seconds.

    Returns
    -------
    ndarray, (N,) int64
    """
    query = np.asarray(query, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    out = np.full(len(query), -1, dtype=np.int64)
    if len(reference) == 0 or len(query) == 0:
        return out
    hi = np.minimum(np.searchsorted(reference, query), len(reference) - 1)
    lo = np.maximum(hi - 1, 0)
    best = np.where(np.abs(reference[lo] - query) <= np.abs(reference[hi] - query), lo, hi)
    ok = np.abs(reference[best] - query) <= tolerance
    out[ok] = best[ok]
    return out


def read_intrinsics_file(path: str | Path) -> tuple[Intrinsics, float, tuple[float, ...]]:
    """Read ``intrinsics.txt``: ``fx fy cx cy width height depth_scale [k1 k2 p1 p2 k3]``.

    Returns
    -------
    intrinsics : Intrinsics
    depth_scale : float
    distortion : tuple of 5 floats (zeros when absent)
    """
    path = Path(path)
    text = read_text(path, "intrinsics file")
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if len(lines) != 1:
        raise DataError(path, f"expected one line 'fx fy cx cy width height depth_scale', found {len(lines)} lines")
    fields = lines[0].split()
    if len(fields) not in (7, 12):
        raise DataError(path, f"expected 7 values 'fx fy cx cy width height depth_scale' "
                              f"(or 12 with k1 k2 p1 p2 k3), found {len(fields)}")
    try:
        v = [float(x) for x in fields]
    except ValueError:
        raise DataError(path, f"not a number in {lines[0]!r}") from None
    if not all(np.isfinite(v)):
        raise DataError(path, "intrinsics contain NaN or infinite values")
    if v[4] != int(v[4]) or v[5] != int(v[5]):
        raise DataError(path, f"image size must be whole pixels, found {fields[4]}x{fields[5]}")
    try:
        intr = Intrinsics(v[0], v[1], v[2], v[3], int(v[4]), int(v[5]))
    except ValueError as exc:
        raise DataError(path, str(exc)) from None
    if v[6] <= 0:
        raise DataError(path, f"depth scale must be positive, found {fields[6]}")
    dist = tuple(v[7:12]) if len(v) == 12 else (0.0,) * 5
    return intr, v[6], dist


def detect_tum_camera(name: str) -> str | None:
    """``'fr1'``, ``'fr2'`` or ``'fr3'`` from a TUM sequence name, else ``None``."""
    m = re.search(r"(?:freiburg|fr)([123])(?![0-9])", name.lower())
    return f"fr{m.group(1)}" if m else None


# ------------------------------------------------------------------------- sequences
@dataclass
class FrameRecord:
    """What a file-based sequence knows about one frame before reading its images."""

    timestamp: float
    depth_path: Path
    rgb_path: Path
    T_WC: np.ndarray
    stamp: str


class FileSequence(Sequence):
    """Base of the readers of folder layouts: lazy frames from image files.

    Subclasses fill ``self._records``, ``self._intrinsics``, ``self.depth_scale`` and
    may override :meth:`_extra` to add ground-truth images to a frame.
    """

    def __init__(self, path: Path, name: str):
        self.path = Path(path)
        self.name = name
        self._records: list[FrameRecord] = []
        self._intrinsics: Intrinsics | None = None
        self.depth_scale = TUM_DEPTH_SCALE
        self.undistorter: Undistorter | None = None
        self.skipped_no_pose = 0
        self.skipped_no_rgb = 0
        self._scale_checked = False
        #: Counts (and warns once about) saturated depth pixels of this sequence.
        self.saturation = SaturatedDepthWarner()

    @property
    def intrinsics(self) -> Intrinsics:
        assert self._intrinsics is not None
        return self._intrinsics

    def __len__(self) -> int:
        return len(self._records)

    @property
    def timestamps(self) -> np.ndarray:
        return np.array([r.timestamp for r in self._records], dtype=np.float64)

    @property
    def poses(self) -> np.ndarray:
        if not self._records:
            return np.zeros((0, 4, 4))
        return np.stack([r.T_WC for r in self._records])

    def _read_rgbd(self, rec: FrameRecord) -> tuple[np.ndarray, np.ndarray]:
        shape = self.intrinsics.shape
        depth = read_depth_png(rec.depth_path, self.depth_scale, saturation=self.saturation)
        if depth.shape != shape:
            raise DataError(rec.depth_path, f"depth image is {depth.shape[1]}x{depth.shape[0]} pixels but the "
                                            f"camera is {shape[1]}x{shape[0]} (width x height)")
        rgb = read_rgb(rec.rgb_path)
        if rgb.shape[:2] != depth.shape:
            raise DataError(rec.rgb_path, f"colour image is {rgb.shape[1]}x{rgb.shape[0]} pixels but its depth "
                                          f"image {rec.depth_path.name} is {depth.shape[1]}x{depth.shape[0]}")
        if not self._scale_checked and np.any(depth > 0):  # (checked once, on the first frame with depth)
            self._scale_checked = True
            check_depth_scale(depth, rec.depth_path, self.depth_scale)
        if self.undistorter is not None:
            rgb = self.undistorter.rgb(rgb)
            depth = self.undistorter.depth(depth)
        return rgb, depth

    def _extra(self, index: int, rec: FrameRecord, frame: Frame) -> None:
        """Hook for subclasses: attach further images to ``frame``."""

    def load(self, index: int) -> Frame:
        rec = self._records[index]
        try:
            rgb, depth = self._read_rgbd(rec)
            frame = Frame(rgb=rgb, depth=depth, T_WC=rec.T_WC.copy(), timestamp=rec.timestamp,
                          intrinsics=self.intrinsics, index=index)
            frame.extras["depth_path"] = str(rec.depth_path)
            self._extra(index, rec, frame)
        except PermissionError as exc:  # e.g. looking for a ground-truth image in a folder we may not read
            raise DataError(exc.filename or rec.depth_path, "permission denied") from None
        return frame

    def _pair_records(self, depth_entries: list[IndexEntry], rgb_entries: list[IndexEntry],
                      trajectory: Trajectory, tolerance: float) -> list[int]:
        """Append a record for each depth image with a colour image and a pose within ``tolerance`` s.

        Counts and warns about the depth images skipped for lack of either.

        Returns
        -------
        list of int
            For each appended record, in order, the index of its entry in ``depth_entries``.
        """
        depth_t = np.array([e.timestamp for e in depth_entries])
        rgb_idx = associate(depth_t, np.array([e.timestamp for e in rgb_entries]), tolerance)
        kept, no_rgb, no_pose = [], [], []
        for i, (e, j) in enumerate(zip(depth_entries, rgb_idx)):
            if j < 0:
                no_rgb.append(e.stamp)
                continue
            T = trajectory.interpolate(e.timestamp, tolerance)
            if T is None:
                no_pose.append(e.stamp)
                continue
            self._records.append(FrameRecord(e.timestamp, e.path, rgb_entries[j].path, T, e.stamp))
            kept.append(i)
        self.skipped_no_rgb, self.skipped_no_pose = len(no_rgb), len(no_pose)
        self._warn_skipped("colour image", no_rgb, tolerance, stacklevel=4)
        self._warn_skipped("pose", no_pose, tolerance, stacklevel=4)
        return kept

    def _warn_skipped(self, what: str, stamps: list[str], tolerance: float, stacklevel: int = 3) -> None:
        if stamps:
            shown = ", ".join(stamps[:3]) + (" ..." if len(stamps) > 3 else "")
            warnings.warn(
                f"{self.path}: {len(stamps)} depth frame(s) have no {what} within {tolerance:g} s and "
                f"were skipped (timestamps {shown})",
                DataWarning,
                stacklevel=stacklevel,
            )


class TumSequence(FileSequence):
    """A TUM RGB-D sequence folder (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The sequence folder (holding ``rgb.txt``, ``depth.txt``, ``groundtruth.txt``).
    tolerance : float
        Largest time difference in seconds for pairing colour with depth and for
        finding a pose (default 0.02).
    camera : {'fr1', 'fr2', 'fr3'}, optional
        Which TUM camera (its published calibration and distortion). When omitted:
        ``intrinsics.txt`` if present, else detected from the folder name.
    intrinsics : Intrinsics, optional
        Override the intrinsics (then no distortion is assumed).
    depth_scale : float, optional
        Override the depth scale (default 5000, or the one in ``intrinsics.txt``).
    undistort : bool
        Undistort Freiburg 1/2 images with the published coefficients (default);
        ``False`` reads them as they are and warns.
    trajectory : str or Path, optional
        A TUM trajectory file to use instead of ``groundtruth.txt``.
    check_files : bool
        Check at opening that every listed image exists (default ``True``).

    Attributes
    ----------
    skipped_no_pose, skipped_no_rgb : int
        Depth frames skipped for lack of a pose / a colour image within the tolerance.
    camera : CameraModel
    """

    def __init__(self, path: str | Path, tolerance: float = DEFAULT_TOLERANCE, camera: str | None = None,
                 intrinsics: Intrinsics | None = None, depth_scale: float | None = None,
                 undistort: bool = True, trajectory: str | Path | None = None, check_files: bool = True):
        path = Path(path)
        if not path.is_dir():
            raise DataError(path, "TUM sequence folder does not exist" if not path.exists()
                            else "expected a TUM sequence folder, found a file")
        super().__init__(path, path_name(path))
        self.tolerance = float(tolerance)
        self.camera = self._camera_model(camera, intrinsics)
        if depth_scale is not None:
            if not depth_scale > 0:
                raise ValueError(f"depth scale must be positive, got {depth_scale}")
            self.depth_scale = float(depth_scale)
        self._intrinsics = self.camera.intrinsics
        if self.camera.is_distorted:
            if undistort:
                K = self._intrinsics.K
                self.undistorter = Undistorter(K, self.camera.distortion, (self._intrinsics.width,
                                                                           self._intrinsics.height))
            else:
                warnings.warn(f"{path}: images of this camera are not undistorted (distortion "
                              f"{self.camera.distortion}); reading them as pinhole images",
                              DataWarning, stacklevel=2)

        depth_entries = read_index(path / "depth.txt", check_files)
        rgb_entries = read_index(path / "rgb.txt", check_files)
        traj_path = Path(trajectory) if trajectory is not None else path / "groundtruth.txt"
        if not traj_path.is_file():
            raise DataError(traj_path, "no trajectory file: TUM frames need poses (groundtruth.txt, or a "
                                       "trajectory file given to the reader as trajectory=FILE)")
        self.trajectory: Trajectory = read_tum_trajectory(traj_path)
        self._build_records(depth_entries, rgb_entries)

    def _camera_model(self, camera: str | None, intrinsics: Intrinsics | None) -> CameraModel:
        if intrinsics is not None:
            return CameraModel(intrinsics)
        file = self.path / "intrinsics.txt"
        if camera is None and file.is_file():
            intr, scale, dist = read_intrinsics_file(file)
            self.depth_scale = scale
            return CameraModel(intr, dist)
        key = camera or detect_tum_camera(self.name)
        if key is None:
            warnings.warn(f"{self.path}: unknown TUM camera (name mentions no freiburg1/2/3 and there is "
                          f"no intrinsics.txt); using the default 525/525/319.5/239.5", DataWarning, stacklevel=3)
            return TUM_DEFAULT_CAMERA
        if key not in TUM_CAMERAS:
            raise ValueError(f"unknown TUM camera {key!r}; known: {sorted(TUM_CAMERAS)}")
        return TUM_CAMERAS[key]

    def _build_records(self, depth_entries: list[IndexEntry], rgb_entries: list[IndexEntry]) -> None:
        if not depth_entries:
            raise DataError(self.path / "depth.txt", "lists no depth images")
        self._pair_records(depth_entries, rgb_entries, self.trajectory, self.tolerance)
        if not self._records:
            raise DataError(self.path, "no frame has both a colour image and a pose within "
                                       f"{self.tolerance:g} s of its depth image")


def read_tum(path: str | Path, **kwargs) -> TumSequence:
    """Open a TUM RGB-D sequence folder (see :class:`TumSequence`)."""
    return TumSequence(path, **kwargs)


def is_tum(path: str | Path) -> bool:
    """Whether ``path`` looks like a TUM RGB-D folder (``rgb.txt`` and ``depth.txt``)."""
    path = Path(path)
    return path.is_dir() and (path / "rgb.txt").is_file() and (path / "depth.txt").is_file()
