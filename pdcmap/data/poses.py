"""Rigid poses: quaternions, interpolation, and TUM-format trajectory files.

Quaternions are ``(qx, qy, qz, qw)`` (scalar last, as in TUM files and ROS); poses are
4x4 camera-to-world matrices ``T_WC``. A TUM trajectory file holds one pose per line,
``timestamp tx ty tz qx qy qz qw``; lines starting with ``#`` are comments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdcmap.errors import DataError
from pdcmap.io_utils import atomic_write_text, read_text

# How far a stored quaternion's norm may be from 1 before the file is rejected. TUM
# files print 4 decimals, so their norms are off by up to ~2e-4.
QUATERNION_NORM_TOLERANCE = 1e-2


# ------------------------------------------------------------------------ quaternions
def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion.

    Parameters
    ----------
    q : array_like, (4,) or (N, 4)
        ``(qx, qy, qz, qw)``; normalised here.

    Returns
    -------
    ndarray, (3, 3) or (N, 3, 3) float64
    """
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R[0] if single else R


def matrix_to_quat(R) -> np.ndarray:
    """Unit quaternion ``(qx, qy, qz, qw)`` of a rotation matrix, with ``qw >= 0``.

    Uses Shepperd's method (branch on the largest diagonal term) for accuracy near
    180-degree rotations.

    Parameters
    ----------
    R : array_like, (3, 3) or (N, 3, 3)

    Returns
    -------
    ndarray, (4,) or (N, 4) float64
    """
    R = np.asarray(R, dtype=np.float64)
    single = R.ndim == 2
    R = R.reshape(-1, 3, 3)
    q = np.empty((len(R), 4))
    for i, m in enumerate(R):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = math.sqrt(tr + 1.0) * 2
            q[i] = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            q[i] = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        elif m[1, 1] > m[2, 2]:
            s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            q[i] = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        else:
            s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            q[i] = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    return q[0] if single else q


def pose_from_tq(t, q) -> np.ndarray:
    """4x4 pose from a translation ``(3,)`` and a quaternion ``(qx, qy, qz, qw)``."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(q)
    T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


def tq_from_pose(T) -> tuple[np.ndarray, np.ndarray]:
    """Translation ``(3,)`` and quaternion ``(qx, qy, qz, qw)`` of a 4x4 pose."""
    T = np.asarray(T, dtype=np.float64)
    return T[:3, 3].copy(), matrix_to_quat(T[:3, :3])


def slerp(q0, q1, s: float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions.

    Takes the shorter arc (``q`` and ``-q`` are the same rotation).

    Parameters
    ----------
    q0, q1 : array_like, (4,)
        ``(qx, qy, qz, qw)``.
    s : float
        0 gives ``q0``, 1 gives ``q1``.

    Returns
    -------
    ndarray, (4,) unit quaternion
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    q0 = q0 / np.linalg.norm(q0)
    q1 = q1 / np.linalg.norm(q1)
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1 = -q1
        dot = -dot
    if dot > 0.9995:  # nearly parallel: linear interpolation is accurate and stable
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(dot, 1.0))
    sin_theta = math.sin(theta)
    return (math.sin((1.0 - s) * theta) * q0 + math.sin(s * theta) * q1) / sin_theta


def interpolate_pose(T0, T1, s: float) -> np.ndarray:
    """Pose between ``T0`` (s = 0) and ``T1`` (s = 1): linear in translation, slerp in rotation."""
    t0, q0 = tq_from_pose(T0)
    t1, q1 = tq_from_pose(T1)
    return pose_from_tq((1.0 - s) * t0 + s * t1, slerp(q0, q1, s))


def trajectory_length(positions) -> float:
    """Length in metres of the polyline through ``positions`` (N, 3)."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


# ------------------------------------------------------------------------- trajectory
@dataclass
class Trajectory:
    """A time-stamped sequence of poses, sorted by time.

    Attributes
    ----------
    timestamps : ndarray, (N,) float64
        Seconds, strictly increasing.
    positions : ndarray, (N, 3) float64
        Metres.
    quaternions : ndarray, (N, 4) float64
        Unit ``(qx, qy, qz, qw)``.
    source : Path or None
        File the trajectory was read from (for messages).
    """

    timestamps: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    source: Path | None = None

    def __post_init__(self) -> None:
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64).reshape(-1)
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.quaternions = np.asarray(self.quaternions, dtype=np.float64).reshape(-1, 4)
        n = len(self.timestamps)
        if len(self.positions) != n or len(self.quaternions) != n:
            raise ValueError("timestamps, positions and quaternions must have the same length")
        if n > 1 and np.any(np.diff(self.timestamps) <= 0):
            raise DataError(self.source, "trajectory timestamps are not strictly increasing")

    @classmethod
    def from_poses(cls, timestamps, poses, source: Path | None = None) -> "Trajectory":
        """Build from ``(N,)`` timestamps and ``(N, 4, 4)`` poses."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        return cls(np.asarray(timestamps, dtype=np.float64), poses[:, :3, 3].copy(),
                   matrix_to_quat(poses[:, :3, :3]).reshape(-1, 4), source)

    def __len__(self) -> int:
        return len(self.timestamps)

    def pose(self, i: int) -> np.ndarray:
        """The 4x4 pose of sample ``i``."""
        return pose_from_tq(self.positions[i], self.quaternions[i])

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) poses."""
        out = np.tile(np.eye(4), (len(self), 1, 1))
        if len(self):
            out[:, :3, :3] = quat_to_matrix(self.quaternions)
            out[:, :3, 3] = self.positions
        return out

    def nearest_gap(self, t: float) -> float:
        """Time in seconds from ``t`` to the nearest sample (inf if empty)."""
        if not len(self):
            return math.inf
        i = int(np.searchsorted(self.timestamps, t))
        gaps = [abs(self.timestamps[j] - t) for j in (i - 1, i) if 0 <= j < len(self)]
        return min(gaps)

    def interpolate(self, t: float, tolerance: float = 0.02) -> np.ndarray | None:
        """The pose at time ``t``, or ``None`` if no sample lies within ``tolerance``.

        Between two samples the pose is interpolated (linear translation, slerp
        rotation); at an exact sample it is that sample; just outside the covered span
        (but within ``tolerance`` of the end) it is the end sample, never extrapolated.

        Parameters
        ----------
        t : float
            Seconds.
        tolerance : float
            Largest allowed distance in seconds to the nearest sample.
        """
        n = len(self)
        if n == 0 or self.nearest_gap(t) > tolerance:
            return None
        ts = self.timestamps
        i = int(np.searchsorted(ts, t))  # ts[i-1] < t <= ts[i]
        if i < n and ts[i] == t:
            return self.pose(i)
        if i == 0:
            return self.pose(0)
        if i == n:
            return self.pose(n - 1)
        s = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
        p = (1.0 - s) * self.positions[i - 1] + s * self.positions[i]
        return pose_from_tq(p, slerp(self.quaternions[i - 1], self.quaternions[i], s))

    @property
    def length(self) -> float:
        """Path length in metres."""
        return trajectory_length(self.positions)


def validate_quaternion(q, where: str | Path | None, line: int | None = None,
                        tolerance: float = QUATERNION_NORM_TOLERANCE) -> np.ndarray:
    """Check a ``(qx, qy, qz, qw)`` quaternion is finite and of unit norm; return it normalised.

    Raises
    ------
    DataError
        Naming ``where`` (a file) and ``line``.
    """
    q = np.asarray(q, dtype=np.float64)
    at = f"line {line}: " if line is not None else ""
    if not np.all(np.isfinite(q)):
        raise DataError(where, f"{at}quaternion contains NaN or infinite values ({_fmt(q)})")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > tolerance:
        raise DataError(where, f"{at}quaternion ({_fmt(q)}) is not a unit quaternion (norm {norm:.6g})")
    return q / norm


def _fmt(values) -> str:
    return " ".join(f"{v:.6g}" for v in np.asarray(values).reshape(-1))


def read_tum_trajectory(path: str | Path, quaternion_tolerance: float = QUATERNION_NORM_TOLERANCE) -> Trajectory:
    """Read a TUM trajectory file (``timestamp tx ty tz qx qy qz qw`` per line).

    Lines are sorted by timestamp; for duplicated timestamps the first line wins.

    Raises
    ------
    DataError
        Missing file; a line without 8 numbers; NaN positions; NaN or non-unit
        quaternions (naming the file and the line).
    """
    path = Path(path)
    text = read_text(path, "trajectory file")
    stamps, positions, quats = [], [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 8:
            raise DataError(path, f"line {lineno}: expected 8 values 'timestamp tx ty tz qx qy qz qw', "
                                  f"found {len(fields)}")
        try:
            values = [float(v) for v in fields]
        except ValueError:
            raise DataError(path, f"line {lineno}: not a number in {line!r}") from None
        if not all(math.isfinite(v) for v in values[:4]):
            raise DataError(path, f"line {lineno}: timestamp or position is NaN or infinite")
        stamps.append(values[0])
        positions.append(values[1:4])
        quats.append(validate_quaternion(values[4:8], path, lineno, quaternion_tolerance))
    if not stamps:
        raise DataError(path, "trajectory file holds no poses")
    stamps_a = np.asarray(stamps)
    order = np.argsort(stamps_a, kind="stable")
    stamps_a = stamps_a[order]
    keep = np.concatenate([[True], np.diff(stamps_a) > 0])
    order = order[keep]
    return Trajectory(stamps_a[keep], np.asarray(positions)[order], np.asarray(quats)[order], source=path)


def format_timestamp(t: float) -> str:
    """Timestamps as written by pdcmap: fixed-point with microseconds (``%.6f``)."""
    return f"{t:.6f}"


def write_tum_trajectory(path: str | Path, timestamps, poses, header: str = "ground truth trajectory") -> None:
    """Write poses as a TUM trajectory file, atomically.

    Numbers are written with ``repr`` precision, so reading them back gives the same
    floats (the rotation round trip through a quaternion is exact to ~1e-16).

    Parameters
    ----------
    path : str or Path
    timestamps : (N,) float
        Seconds (written with microsecond precision).
    poses : (N, 4, 4) float
        Camera-to-world poses.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    timestamps = np.asarray(timestamps, dtype=np.float64).reshape(-1)
    if len(poses) != len(timestamps):
        raise ValueError(f"{len(timestamps)} timestamps but {len(poses)} poses")
    lines = [f"# {header}", "# timestamp tx ty tz qx qy qz qw"]
    if len(poses):
        quats = matrix_to_quat(poses[:, :3, :3]).reshape(-1, 4)
        for t, T, q in zip(timestamps, poses, quats):
            values = " ".join(repr(float(v)) for v in (*T[:3, 3], *q))
            lines.append(f"{format_timestamp(t)} {values}")
    atomic_write_text(path, "\n".join(lines) + "\n")
