"""InteriorNet sequences (the ViSim layout).

A scene folder holds one folder per lighting and trajectory, e.g. ``original_1_1/``
with ``cam0/data/<t_ns>.png`` (colour) and ``depth0/data/<t_ns>.png`` (16-bit depth in
millimetres, measured as the Euclidean distance along the ray), and
``velocity_angular_1_1/`` with ``cam0_gt.visim`` (poses: ``t_ns, x, y, z, qw, qx, qy,
qz`` per line, camera-to-world with an OpenGL-style camera: x right, y up, z backward)
and ``cam0.ccam`` (intrinsics ``f cx cy ...``; default 600, 320, 240 at 640x480,
scaled to the stored image size).

The reader converts ray lengths to z-depth (``z = r / sqrt(1 + x'^2 + y'^2)`` with
``x' = (u - cx) / fx``) and the camera convention to OpenCV (``T_WC = T_gl diag(1, -1,
-1, 1)``), so frames follow pdcmap's conventions. It accepts the scene folder (choose
``light`` and ``trajectory``) or one lighting/trajectory folder; ``cam0_gt.visim`` may
lie in that folder or in the matching ``velocity_angular_*`` folder beside it.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from pdcmap.data.frame import Intrinsics, path_name
from pdcmap.data.imageio import read_image
from pdcmap.data.poses import Trajectory, matrix_to_quat, quat_to_matrix, validate_quaternion
from pdcmap.data.tum import DEFAULT_TOLERANCE, FileSequence, FrameRecord
from pdcmap.errors import DataError
from pdcmap.io_utils import read_text

INTERIORNET_DEPTH_SCALE = 1000.0
INTERIORNET_INTRINSICS = Intrinsics(600.0, 600.0, 320.0, 240.0, 640, 480)
# OpenGL camera (y up, z backward) to OpenCV camera (y down, z forward).
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def _trajectory_dirs(scene: Path) -> list[Path]:
    return sorted(p for p in scene.iterdir() if p.is_dir() and (p / "depth0" / "data").is_dir())


def is_interiornet(path: str | Path) -> bool:
    """Whether ``path`` is an InteriorNet scene or lighting/trajectory folder."""
    path = Path(path)
    if not path.is_dir():
        return False
    if (path / "depth0" / "data").is_dir() and (path / "cam0" / "data").is_dir():
        return True
    try:
        return bool(_trajectory_dirs(path)) and any(path.glob("velocity_angular_*"))
    except OSError:
        return False


def read_visim(path: str | Path) -> Trajectory:
    """Read ``cam0_gt.visim`` as a trajectory of OpenCV camera-to-world poses (seconds)."""
    path = Path(path)
    text = read_text(path, "InteriorNet pose file")
    stamps, pos, quats = [], [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f for f in re.split(r"[,\s]+", line) if f]
        if len(fields) < 8:
            raise DataError(path, f"line {lineno}: expected 't_ns, x, y, z, qw, qx, qy, qz', found {len(fields)} values")
        try:
            t_ns = int(fields[0])
            v = [float(f) for f in fields[1:8]]
        except ValueError:
            raise DataError(path, f"line {lineno}: not a number in {line!r}") from None
        if not np.all(np.isfinite(v[:3])):
            raise DataError(path, f"line {lineno}: position is NaN or infinite")
        q_gl = validate_quaternion([v[4], v[5], v[6], v[3]], path, lineno)  # (x, y, z, w)
        stamps.append(t_ns * 1e-9)
        pos.append(v[:3])
        quats.append(q_gl)
    if not stamps:
        raise DataError(path, "pose file holds no poses")
    R_cv = quat_to_matrix(np.asarray(quats)) @ GL_TO_CV[:3, :3]
    order = np.argsort(stamps, kind="stable")
    return Trajectory(np.asarray(stamps)[order], np.asarray(pos)[order],
                      matrix_to_quat(R_cv).reshape(-1, 4)[order], source=path)


def read_ccam(path: str | Path, shape_default: Intrinsics = INTERIORNET_INTRINSICS) -> Intrinsics:
    """Intrinsics from the first camera line of a ViSim ``cam0.ccam`` file."""
    path = Path(path)
    for line in read_text(path, "camera file").splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) < 15:
            continue  # format version / camera count lines
        try:
            f, cx, cy = (float(x) for x in fields[:3])
            w, h = int(float(fields[13])), int(float(fields[14]))
            return Intrinsics(f, f, cx, cy, w, h)
        except ValueError as exc:
            raise DataError(path, f"invalid camera line ({exc})") from None
    raise DataError(path, "no camera line 'f cx cy d0 d1 d2 qw qx qy qz x y z width height'")


def ray_length_to_z(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Convert per-pixel Euclidean ray lengths (m) to camera z-depth (m)."""
    h, w = depth.shape
    x = (np.arange(w, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    y = (np.arange(h, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    factor = 1.0 / np.sqrt(1.0 + x[None, :] ** 2 + y[:, None] ** 2)
    return (depth * factor).astype(np.float32)


class InteriorNetSequence(FileSequence):
    """An InteriorNet trajectory (see the module docstring).

    Parameters
    ----------
    path : str or Path
        Scene folder or one lighting/trajectory folder (holding ``cam0/`` and ``depth0/``).
    light : str
        Lighting of the scene folder to read (``'original'`` or ``'random'``).
    trajectory : int
        Trajectory number within the scene folder.
    tolerance : float
        Seconds, for the pose look-up.
    depth_is_ray_length : bool
        Convert the stored Euclidean ray length to z-depth (InteriorNet's convention).
    """

    def __init__(self, path: str | Path, light: str = "original", trajectory: int = 1,
                 tolerance: float = DEFAULT_TOLERANCE, depth_is_ray_length: bool = True):
        path = Path(path)
        if not path.is_dir():
            raise DataError(path, "InteriorNet folder does not exist")
        if not (path / "depth0" / "data").is_dir():
            chosen = path / f"{light}_{trajectory}_{trajectory}"
            if not (chosen / "depth0" / "data").is_dir():
                found = ", ".join(p.name for p in _trajectory_dirs(path)) or "none"
                raise DataError(path, f"no {chosen.name}/depth0/data in this InteriorNet scene (found: {found})")
            path = chosen
        super().__init__(path, f"{path_name(path.resolve().parent)}/{path_name(path)}")
        self.tolerance = float(tolerance)
        self.depth_scale = INTERIORNET_DEPTH_SCALE
        self.depth_is_ray_length = depth_is_ray_length
        gt_dir = self._ground_truth_dir(path)
        ccam = gt_dir / "cam0.ccam"
        self.trajectory = read_visim(gt_dir / "cam0_gt.visim")
        self._ray_factor: np.ndarray | None = None

        depth_files = sorted((path / "depth0" / "data").glob("*.png"), key=lambda p: _ns(p))
        if not depth_files:
            raise DataError(path / "depth0" / "data", "holds no depth images")
        if ccam.is_file():
            self._intrinsics = read_ccam(ccam)
        else:  # InteriorNet's camera (600 px focal length at 640x480), at the stored size
            h, w = read_image(depth_files[0]).shape[:2]
            self._intrinsics = INTERIORNET_INTRINSICS.scaled(w, h)
        no_pose = []
        for depth_path in depth_files:
            rgb_path = path / "cam0" / "data" / depth_path.name
            if not rgb_path.is_file():
                raise DataError(rgb_path, f"colour image of depth image {depth_path.name} does not exist")
            t = _ns(depth_path) * 1e-9
            T = self.trajectory.interpolate(t, self.tolerance)
            if T is None:
                no_pose.append(depth_path.stem)
                continue
            self._records.append(FrameRecord(t, depth_path, rgb_path, T, depth_path.stem))
        self.skipped_no_pose = len(no_pose)
        self._warn_skipped("pose", no_pose, self.tolerance)
        if not self._records:
            raise DataError(path, f"no depth image has a pose in {self.trajectory.source} within "
                                  f"{self.tolerance:g} s")

    @staticmethod
    def _ground_truth_dir(path: Path) -> Path:
        if (path / "cam0_gt.visim").is_file():
            return path
        m = re.search(r"_(\d+_\d+)$", path.name)
        if m and (path.parent / f"velocity_angular_{m.group(1)}" / "cam0_gt.visim").is_file():
            return path.parent / f"velocity_angular_{m.group(1)}"
        for d in sorted(path.glob("velocity_angular_*")) + sorted(path.parent.glob("velocity_angular_*")):
            if (d / "cam0_gt.visim").is_file():
                return d
        raise DataError(path, "no cam0_gt.visim found (in the folder or a velocity_angular_* folder beside it)")

    def _read_rgbd(self, rec: FrameRecord) -> tuple[np.ndarray, np.ndarray]:
        rgb, depth = super()._read_rgbd(rec)
        if self.depth_is_ray_length:
            if self._ray_factor is None:
                self._ray_factor = ray_length_to_z(np.ones(depth.shape), self.intrinsics)
            depth = (depth * self._ray_factor).astype(np.float32)
        return rgb, depth


def _ns(path: Path) -> int:
    try:
        return int(path.stem)
    except ValueError:
        raise DataError(path, "InteriorNet image names must be integer nanosecond timestamps") from None


def read_interiornet(path: str | Path, **kwargs) -> InteriorNetSequence:
    """Open an InteriorNet trajectory (see :class:`InteriorNetSequence`)."""
    return InteriorNetSequence(path, **kwargs)
