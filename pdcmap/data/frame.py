"""The RGB-D data model: camera intrinsics, frames and sequences.

Conventions (DESIGN.md): right-handed OpenCV camera frame (x right, y down, z forward);
poses are camera-to-world ``T_WC`` (4x4); depth is the camera-frame z in metres, float32,
with 0 or NaN meaning "no measurement".
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Iterator, Sequence as TypingSequence

import numpy as np

from pdcmap.errors import ConfigError

# Codes of the per-pixel cause of a missing raw depth value (synthetic data only).
HOLE_NONE = 0
HOLE_RANGE = 1  # outside the sensor's [min, max] range
HOLE_MATERIAL = 2  # specular / dark / transparent material dropout
HOLE_GRAZING = 3  # grazing incidence
HOLE_SHADOW = 4  # not visible from the projector
HOLE_EDGE = 5  # band at a depth discontinuity
HOLE_NO_SURFACE = 6  # the ray hit nothing
HOLE_CAUSES = {
    HOLE_RANGE: "range",
    HOLE_MATERIAL: "material",
    HOLE_GRAZING: "grazing",
    HOLE_SHADOW: "shadow",
    HOLE_EDGE: "edge",
    HOLE_NO_SURFACE: "no_surface",
}

# Codes of boundary_gt.
BOUNDARY_NONE = 0
BOUNDARY_OCCLUSION = 1
BOUNDARY_CREASE = 2


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera intrinsics.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (pixel centres at integer coordinates, so the image
        centre of a 640-wide image is 319.5).
    width, height : int
        Image size in pixels.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"intrinsics {name} must be finite, got {v}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)``."""
        return (self.height, self.width)

    def scaled(self, width: int, height: int) -> "Intrinsics":
        """Intrinsics of the same camera resampled to ``width`` x ``height`` pixels."""
        sx = width / self.width
        sy = height / self.height
        return Intrinsics(
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            width=int(width),
            height=int(height),
        )

    def as_tuple(self) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)``."""
        return (self.fx, self.fy, self.cx, self.cy)


@dataclass
class Frame:
    """One RGB-D frame.

    Attributes
    ----------
    rgb : ndarray, (H, W, 3) uint8
    depth : ndarray, (H, W) float32
        Raw sensor depth in metres; 0 or NaN = no measurement.
    T_WC : ndarray, (4, 4) float64
        Camera-to-world pose.
    timestamp : float
        Seconds.
    intrinsics : Intrinsics
    depth_gt : ndarray, (H, W) float32, optional
        Ground-truth depth in metres (synthetic data; 0 = no surface).
    normals_gt : ndarray, (H, W, 3) float32, optional
        Unit surface normals in the camera frame, facing the camera.
    boundary_gt : ndarray, (H, W) uint8, optional
        0 none, 1 occlusion edge, 2 crease.
    material : ndarray, (H, W) int32, optional
        Per-pixel material id (-1 = no surface).
    hole_cause : ndarray, (H, W) uint8, optional
        Why raw depth is missing (``HOLE_*`` codes), synthetic data only.
    index : int
        Position of the frame in its sequence.
    """

    rgb: np.ndarray
    depth: np.ndarray
    T_WC: np.ndarray
    timestamp: float
    intrinsics: Intrinsics
    depth_gt: np.ndarray | None = None
    normals_gt: np.ndarray | None = None
    boundary_gt: np.ndarray | None = None
    material: np.ndarray | None = None
    hole_cause: np.ndarray | None = None
    index: int = 0
    extras: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the images."""
        return self.depth.shape

    def valid_mask(self) -> np.ndarray:
        """Boolean mask of pixels with a raw depth measurement."""
        return np.isfinite(self.depth) & (self.depth > 0)

    def with_depth(self, depth: np.ndarray) -> "Frame":
        """A copy of this frame with another depth image."""
        return replace(self, depth=depth)


#: The parts of a frame :func:`frame_digest` can cover (attribute names of :class:`Frame`).
FRAME_PARTS = ("rgb", "depth", "T_WC", "timestamp", "depth_gt", "normals_gt", "boundary_gt", "material",
               "hole_cause")


def frame_digest(frame: Frame, parts: Iterable[str] = FRAME_PARTS) -> str:
    """SHA-256 (64 hex digits) of a frame's decoded content: what resumable runs record
    to notice that the data of a frame changed under them.

    Parameters
    ----------
    frame : Frame
    parts : iterable of str
        Which of :data:`FRAME_PARTS` to cover, e.g. ``("rgb", "depth")`` for what a
        completion is computed from. Each part's name, dtype, shape and bytes enter the
        hash; an absent optional part (``depth_gt=None``) enters as absent.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        A part not in :data:`FRAME_PARTS`.
    """
    h = hashlib.sha256()
    for name in parts:
        if name not in FRAME_PARTS:
            raise ValueError(f"unknown frame part {name!r}; known: {FRAME_PARTS}")
        value = getattr(frame, name)
        h.update(name.encode() + b"\0")
        if value is None:
            h.update(b"none\0")
            continue
        array = np.ascontiguousarray(value)
        h.update(f"{array.dtype.str}{array.shape}\0".encode())
        h.update(array.data)  # C-contiguous: hashed without a copy
    return h.hexdigest()


def validate_pose(T: np.ndarray, where: str = "pose", tol: float = 1e-3) -> np.ndarray:
    """Check that ``T`` is a finite rigid 4x4 transform; return it as float64.

    Raises
    ------
    ValueError
        Naming ``where`` and the problem (shape, NaN, non-orthonormal rotation).
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{where}: expected a 4x4 matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{where}: pose contains NaN or infinite values")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > tol or abs(np.linalg.det(R) - 1.0) > tol:
        raise ValueError(f"{where}: rotation part is not orthonormal (not a rigid transform)")
    if np.abs(T[3] - np.array([0, 0, 0, 1.0])).max() > 1e-9:
        raise ValueError(f"{where}: last row must be [0 0 0 1]")
    return T


def path_name(path: str | Path) -> str:
    """What a sequence read from ``path`` is called: the name of the resolved path, so
    that ``"."`` or ``"seq/.."`` name the folder they stand for (a file's name keeps
    its suffix)."""
    resolved = Path(path).resolve()
    return resolved.name or str(resolved)


class Sequence(ABC):
    """A lazy, indexable sequence of frames.

    Subclasses implement :meth:`__len__`, :meth:`load` (read one frame from disk) and the
    cheap metadata properties; images are read only when a frame is asked for.

    Attributes
    ----------
    name : str
        Short name (the folder's name for the readers).
    path : Path or None
        The folder or file the sequence was read from; None for sequences made in
        memory.
    depth_scale : float or None
        Raw depth units per metre of the depth images on disk (5000 for TUM, 1000 for
        millimetres); None when the depth was not read from images.
    meta : dict or None
        What the source says about itself beyond the frames (a pdcmap layout's
        ``meta.yaml``, with ``scene.bounds`` for synthetic rooms; a completion
        folder's ``completion.yaml``); None when it says nothing.
    scene_mesh_path : Path or None
        The true scene mesh (``scene.ply`` of a synthetic layout), or None.
    """

    name: str = "sequence"
    path: Path | None = None
    depth_scale: float | None = None
    meta: dict | None = None
    scene_mesh_path: Path | None = None

    @property
    @abstractmethod
    def intrinsics(self) -> Intrinsics:
        """Intrinsics shared by every frame."""

    @abstractmethod
    def __len__(self) -> int: ...

    @abstractmethod
    def load(self, index: int) -> Frame:
        """Read frame ``index`` (0 <= index < len)."""

    @property
    def timestamps(self) -> np.ndarray:
        """(N,) float64 frame timestamps in seconds (may load frames if not overridden)."""
        return np.array([self.load(i).timestamp for i in range(len(self))])

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) float64 camera-to-world poses (may load frames if not overridden)."""
        return np.stack([self.load(i).T_WC for i in range(len(self))]) if len(self) else np.zeros((0, 4, 4))

    @property
    def has_ground_truth(self) -> bool:
        """Whether frames carry ``depth_gt``."""
        return False

    @property
    def location(self) -> Path | str:
        """:attr:`path`, or :attr:`name` for a sequence not read from disk: what error
        messages name the sequence by."""
        return self.path if self.path is not None else self.name

    def first(self, n: int) -> "FirstFrames":
        """The first ``n`` frames (all of them if the sequence is shorter), as a view.

        Raises
        ------
        ConfigError
            If ``n`` < 1.
        """
        return FirstFrames(self, n)

    def between(self, start: int, stop: int | None = None) -> "FrameRange":
        """Frames ``start`` to ``stop - 1`` (to the end without ``stop``), as a view.

        Raises
        ------
        ConfigError
            If the range holds no frame.
        """
        return FrameRange(self, start, stop)

    def __getitem__(self, index: int | slice) -> Frame | list[Frame]:
        if isinstance(index, slice):
            return [self.load(i) for i in range(*index.indices(len(self)))]
        i = int(index)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"frame index {index} out of range for {len(self)} frames")
        return self.load(i)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.load(i)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, frames={len(self)})"


class InMemorySequence(Sequence):
    """A sequence over a list of frames already in memory (tests, generators)."""

    def __init__(self, frames: TypingSequence[Frame], name: str = "memory"):
        if not frames:
            raise ValueError("an in-memory sequence needs at least one frame")
        self._frames = list(frames)
        self.name = name

    @property
    def intrinsics(self) -> Intrinsics:
        return self._frames[0].intrinsics

    def __len__(self) -> int:
        return len(self._frames)

    def load(self, index: int) -> Frame:
        return self._frames[index]

    @property
    def timestamps(self) -> np.ndarray:
        return np.array([f.timestamp for f in self._frames])

    @property
    def poses(self) -> np.ndarray:
        return np.stack([f.T_WC for f in self._frames])

    @property
    def has_ground_truth(self) -> bool:
        return self._frames[0].depth_gt is not None


class DerivedSequence(Sequence):
    """A view of another sequence (:attr:`base`) that changes its frames or their number
    but keeps its camera, metadata, scene mesh and location (what errors name it by).

    Subclasses set :attr:`base`, ``name`` and ``path`` and implement ``__len__`` and
    ``load``; they override what they change (e.g. ``has_ground_truth``).
    """

    base: Sequence

    @property
    def intrinsics(self) -> Intrinsics:
        return self.base.intrinsics

    @property
    def has_ground_truth(self) -> bool:
        return self.base.has_ground_truth

    @property
    def depth_scale(self) -> float | None:  # type: ignore[override]
        return self.base.depth_scale

    @property
    def meta(self) -> dict | None:  # type: ignore[override]
        return self.base.meta

    @property
    def scene_mesh_path(self) -> Path | None:  # type: ignore[override]
        return self.base.scene_mesh_path

    @property
    def location(self) -> Path | str:
        return self.base.location


class FrameRange(DerivedSequence):
    """Frames ``start`` to ``stop - 1`` of a sequence (:meth:`Sequence.between`): same
    name, path, intrinsics, metadata and scene mesh; frame ``i`` of the view is frame
    ``start + i`` of the sequence.

    Parameters
    ----------
    sequence : Sequence
        The full sequence (kept as :attr:`base`).
    start : int
        First frame kept, >= 0.
    stop : int, optional
        One past the last frame kept (default and at most ``len(sequence)``).

    Raises
    ------
    ConfigError
        If the range is empty or starts past the sequence's end.
    """

    def __init__(self, sequence: Sequence, start: int, stop: int | None = None):
        n = len(sequence)
        start = int(start)
        stop = n if stop is None else min(int(stop), n)
        if start < 0 or start >= stop:
            raise ConfigError(f"frames {start}:{stop} of a sequence of {n} frames hold no frame "
                              "(start must be >= 0 and before the end)")
        self.base = sequence
        self.start, self.stop = start, stop
        self.name = sequence.name
        self.path = sequence.path

    def __len__(self) -> int:
        return self.stop - self.start

    def load(self, index: int) -> Frame:
        if not 0 <= index < len(self):
            raise IndexError(f"frame index {index} out of range for {len(self)} frames")
        return self.base.load(self.start + index)

    @property
    def timestamps(self) -> np.ndarray:
        return np.asarray(self.base.timestamps)[self.start:self.stop]

    @property
    def poses(self) -> np.ndarray:
        return np.asarray(self.base.poses)[self.start:self.stop]


class FirstFrames(FrameRange):
    """The first ``n`` frames of a sequence (:meth:`Sequence.first`): same name, path,
    intrinsics, metadata and scene mesh, shorter.

    Parameters
    ----------
    sequence : Sequence
        The full sequence (kept as :attr:`base`).
    n : int
        Frames to keep, >= 1; at most ``len(sequence)`` are.

    Raises
    ------
    ConfigError
        If ``n`` < 1.
    """

    def __init__(self, sequence: Sequence, n: int):
        if n < 1:
            raise ConfigError(f"the number of frames must be >= 1, got {n}")
        super().__init__(sequence, 0, n)

    @property
    def n(self) -> int:
        return len(self)
