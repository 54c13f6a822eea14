"""Hide real depth the way sensors lose it: seeded masks of measured pixels to withhold.

Real sequences have no ground truth, but their raw depth is real: hiding some of it from
a completion method and scoring what comes back on the hidden pixels measures the
method on real data (``pdcmap evaluate-real``). A *hide mode* says which measured
pixels of a frame are hidden:

``range`` (``range:D``)
    every measurement beyond ``D`` m (a range cut), so that the hidden far surfaces are
    what completion must find, as the range holes of a sensor with a shorter range are;
``transplant``
    the invalid pixels of another frame of the same sequence (the *donor*, drawn at
    random at least :attr:`HideConfig.transplant_min_gap` frames away), laid on this
    frame's measured pixels: the real shapes of glossy, dark, edge and far holes;
``blobs``
    spatially coherent random blobs covering :attr:`HideConfig.blob_rate` of the
    measured pixels (the shape of the synthetic sensor's material dropout,
    :func:`pdcmap.data.degrade.coherent_uniform_field`, without its material: a real
    frame does not say which surface is glossy);
``edges``
    bands of :attr:`HideConfig.edge_band_px` pixels along the depth discontinuities of
    the raw depth, each band pixel lost with probability :attr:`HideConfig.edge_dropout`
    (the synthetic sensor's edge holes);
``grazing``
    pixels whose incidence angle, from normals estimated on the smoothed raw depth,
    exceeds :attr:`HideConfig.grazing_angle_deg` (jittered by a smooth random field, as
    the synthetic sensor's grazing holes are).

The synthetic sensor's projector shadows are left out: a real structured-light camera
already loses them to its own projector, so a virtual one with the same baseline hides
next to nothing new.

Every random draw of frame ``i`` comes from :func:`frame_rng` (the seed, the mode's name
and ``i``), so a mask depends on nothing but those: the same whichever frames are read,
in whatever order, on a resumed run or another machine. :class:`HiddenSequence` wraps a
sequence so that each frame's ``depth`` is the raw depth with the hidden pixels set to
0 and its ``depth_gt`` is the full raw depth.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from pdcmap.data.degrade import coherent_uniform_field, incidence_angle
from pdcmap.data.frame import DerivedSequence, Frame, Intrinsics, Sequence
from pdcmap.errors import ConfigError, DataError

#: The hide modes, in the order a report lists them.
HIDE_KINDS: tuple[str, ...] = ("range", "transplant", "blobs", "edges", "grazing")


@dataclass(frozen=True)
class HideMode:
    """One way of hiding measured depth.

    Attributes
    ----------
    kind : str
        One of :data:`HIDE_KINDS`.
    range_m : float or None
        The range cut (m) of kind ``range``; None for the others.
    """

    kind: str
    range_m: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in HIDE_KINDS:
            raise ConfigError(f"unknown hide mode {self.kind!r}; choose from {', '.join(HIDE_KINDS)}")
        if self.kind == "range":
            if self.range_m is None or not math.isfinite(self.range_m) or self.range_m <= 0:
                raise ConfigError(f"a range cut needs a positive distance in metres, got {self.range_m}")
        elif self.range_m is not None:
            raise ConfigError(f"hide mode {self.kind!r} takes no distance")

    @property
    def name(self) -> str:
        """Short name, also a folder name: ``range2m``, ``range2.5m``, ``transplant``, ..."""
        return f"range{self.range_m:g}m" if self.kind == "range" else self.kind

    @property
    def is_range(self) -> bool:
        """Whether the mode hides range holes (a range cut) rather than other holes."""
        return self.kind == "range"


def parse_hide_mode(text: str) -> HideMode:
    """``"range:2.5"`` (or ``"range2.5m"``), ``"transplant"``, ``"blobs"``, ``"edges"``,
    ``"grazing"`` -> :class:`HideMode`.

    Raises
    ------
    ConfigError
        An unknown mode or a bad distance.
    """
    t = text.strip().lower()
    if t.startswith("range"):
        value = t[len("range"):].lstrip(":=").removesuffix("m")
        try:
            return HideMode("range", float(value))
        except ValueError:
            raise ConfigError(f"a range cut looks like range:2.5 (metres), got {text!r}") from None
    return HideMode(t)


@dataclass
class HideConfig:
    """Parameters of the hide modes (pixel sizes at 640 pixels image width, scaled with it).

    Attributes
    ----------
    transplant_min_gap : int or None
        A donor frame lies at least this many frames away (None: a quarter of the
        sequence, at least 1), so that its holes are not this frame's own.
    blob_rate : float
        Share of the measured pixels ``blobs`` hides.
    blob_scale_px : float
        Size of the blobs (pixels).
    edge_band_px : int
        Half-width of the bands along depth discontinuities (pixels).
    edge_jump_rel : float
        Neighbours whose depths differ by more than this share of the nearer one are a
        discontinuity.
    edge_dropout : float
        Probability that a band pixel is hidden.
    grazing_angle_deg, grazing_jitter_deg : float
        Pixels seen at more than ``grazing_angle_deg`` (varied smoothly by
        +-``grazing_jitter_deg``) are hidden. Real sensors already lose pixels beyond
        about 80 deg, so the default is lower.
    normal_window_px : int
        Window of the depth smoothing before the normals are estimated (pixels).
    """

    transplant_min_gap: int | None = None
    blob_rate: float = 0.15
    blob_scale_px: float = 24.0
    edge_band_px: int = 3
    edge_jump_rel: float = 0.05
    edge_dropout: float = 0.8
    grazing_angle_deg: float = 70.0
    grazing_jitter_deg: float = 3.0
    normal_window_px: int = 7

    def __post_init__(self) -> None:
        if self.transplant_min_gap is not None and self.transplant_min_gap < 1:
            raise ConfigError(f"transplant_min_gap must be >= 1, got {self.transplant_min_gap}")
        for name in ("blob_rate", "edge_dropout"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"{name} must lie in (0, 1], got {v}")
        if self.blob_scale_px <= 0 or self.edge_band_px < 1 or self.edge_jump_rel <= 0 or self.normal_window_px < 1:
            raise ConfigError("blob_scale_px, edge_jump_rel must be > 0 and edge_band_px, normal_window_px >= 1")
        if not 0.0 < self.grazing_angle_deg < 90.0 or self.grazing_jitter_deg < 0:
            raise ConfigError(f"grazing_angle_deg must lie in (0, 90) and the jitter be >= 0, got "
                              f"{self.grazing_angle_deg}, {self.grazing_jitter_deg}")


def measured(depth: np.ndarray) -> np.ndarray:
    """Pixels holding a measurement (finite and > 0)."""
    depth = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0)


def frame_rng(seed: int, mode: HideMode, index: int) -> np.random.Generator:
    """The random generator of frame ``index`` under ``mode``: a function of the three only."""
    return np.random.default_rng([int(seed), zlib.crc32(mode.name.encode()), int(index)])


def _scaled(px: float, width: int) -> float:
    return float(px) * width / 640.0


def range_cut_mask(depth: np.ndarray, max_depth_m: float) -> np.ndarray:
    """Measured pixels deeper than ``max_depth_m`` (m)."""
    with np.errstate(invalid="ignore"):
        return measured(depth) & (np.asarray(depth) > max_depth_m)


def transplant_mask(depth: np.ndarray, donor_depth: np.ndarray) -> np.ndarray:
    """Measured pixels of ``depth`` where the donor frame has no measurement."""
    depth, donor_depth = np.asarray(depth), np.asarray(donor_depth)
    if depth.shape != donor_depth.shape:
        raise ValueError(f"donor depth is {donor_depth.shape}, the frame {depth.shape}")
    return measured(depth) & ~measured(donor_depth)


def blob_mask(depth: np.ndarray, rate: float, scale_px: float, rng: np.random.Generator) -> np.ndarray:
    """Measured pixels under coherent random blobs covering ``rate`` of the image."""
    field = coherent_uniform_field(np.shape(depth), scale_px, rng)
    return measured(depth) & (field < rate)


def depth_discontinuities(depth: np.ndarray, jump_rel: float) -> np.ndarray:
    """Measured pixels with a measured 4-neighbour deeper or nearer by more than
    ``jump_rel`` times the nearer depth (both pixels of each such pair)."""
    z = np.where(measured(depth), np.asarray(depth, dtype=np.float64), 0.0)
    ok = z > 0
    out = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        za, zb = z[tuple(a)], z[tuple(b)]
        jump = ok[tuple(a)] & ok[tuple(b)] & (np.abs(za - zb) > jump_rel * np.minimum(za, zb))
        out[tuple(a)] |= jump
        out[tuple(b)] |= jump
    return out


def edge_mask(depth: np.ndarray, band_px: float, jump_rel: float, dropout: float,
              rng: np.random.Generator) -> np.ndarray:
    """Measured pixels within ``band_px`` of a depth discontinuity, each kept hidden with
    probability ``dropout``."""
    edges = depth_discontinuities(depth, jump_rel).astype(np.uint8)
    r = max(1, int(round(band_px)))
    band = cv2.dilate(edges, np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0
    return measured(depth) & band & (rng.random(band.shape) < dropout)


def depth_normals(depth: np.ndarray, intrinsics: Intrinsics, window_px: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Unit camera-frame normals of the raw depth and where they are defined.

    The depth is averaged over a ``window_px`` box (measured pixels only) against sensor
    noise; the normal at a pixel is the cross product of the point differences half a
    window to either side, defined where the windows of those points are fully measured
    and on one surface (no discontinuity in between).

    Returns
    -------
    normals : ndarray, (H, W, 3) float64
    defined : ndarray, (H, W) bool
    """
    ok = measured(depth)
    z = np.where(ok, np.asarray(depth, dtype=np.float64), 0.0)
    k = max(1, int(window_px)) | 1
    num = cv2.boxFilter(z, -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)
    den = cv2.boxFilter(ok.astype(np.float64), -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)
    zs = np.where(ok & (den > 0), num / np.maximum(den, 1.0), 0.0)
    h, w = z.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    points = np.stack([(u - intrinsics.cx) / intrinsics.fx * zs, (v - intrinsics.cy) / intrinsics.fy * zs, zs], -1)
    s = max(1, k // 2)
    du = np.zeros_like(points)
    dv = np.zeros_like(points)
    du[:, s:-s] = points[:, 2 * s:] - points[:, :-2 * s]
    dv[s:-s] = points[2 * s:] - points[:-2 * s]
    both_u = np.zeros((h, w), dtype=bool)
    both_v = np.zeros((h, w), dtype=bool)
    # Only points whose whole window is measured: a partial window (image border, hole
    # edge) biases the average.
    full = den >= k * k - 0.5
    both_u[:, s:-s] = full[:, 2 * s:] & full[:, :-2 * s]
    both_v[s:-s] = full[2 * s:] & full[:-2 * s]
    edges = cv2.dilate(depth_discontinuities(depth, 0.05).astype(np.uint8), np.ones((2 * s + 1, 2 * s + 1), np.uint8))
    defined = ok & both_u & both_v & (edges == 0)
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1)
    defined &= norm > 0
    n = np.where(defined[..., None], n / np.maximum(norm, 1e-12)[..., None], 0.0)
    return n, defined


def grazing_mask(depth: np.ndarray, intrinsics: Intrinsics, angle_deg: float, jitter_deg: float,
                 window_px: int, rng: np.random.Generator) -> np.ndarray:
    """Measured pixels seen at an incidence angle beyond ``angle_deg`` (+- a smooth
    jitter of ``jitter_deg``), from :func:`depth_normals`."""
    normals, defined = depth_normals(depth, intrinsics, window_px)
    theta = incidence_angle(normals, intrinsics)
    field = coherent_uniform_field(np.shape(depth), 4 * _scaled(12.0, intrinsics.width), rng)
    limit = np.deg2rad(angle_deg) + np.deg2rad(jitter_deg) * (2 * field - 1)
    return measured(depth) & defined & (theta > limit)


def donor_index(n: int, index: int, rng: np.random.Generator, min_gap: int | None = None) -> int:
    """The frame whose holes frame ``index`` of an ``n``-frame sequence borrows: drawn
    uniformly among the frames at least ``min_gap`` away (default ``max(1, n // 4)``;
    all other frames if none is that far).

    Raises
    ------
    ConfigError
        If the sequence has a single frame.
    """
    if n < 2:
        raise ConfigError("transplanted holes need at least two frames (holes come from another frame)")
    gap = max(1, n // 4) if min_gap is None else int(min_gap)
    far = [j for j in range(n) if abs(j - index) >= gap]
    candidates = far or [j for j in range(n) if j != index]
    return int(candidates[int(rng.integers(len(candidates)))])


class HiddenSequence(DerivedSequence):
    """A sequence with some measured depth hidden: ``depth`` is the raw depth with the
    hidden pixels set to 0, ``depth_gt`` the full raw depth, ``extras["hidden"]`` the mask.

    Everything else (colour, poses, timestamps, intrinsics) is the base sequence's; the
    base's own ground truth (of a synthetic sequence) is ignored, and so are its normals,
    boundaries, materials and hole causes.

    Parameters
    ----------
    base : Sequence
    mode : HideMode
    seed : int
        Masks are a function of ``seed``, the mode and the frame index (:func:`frame_rng`).
    config : HideConfig, optional
    target : {"raw", "truth"}
        What ``depth_gt`` is: the full raw depth (``"raw"``, the real-data protocol), or
        the base's own ground truth (``"truth"``, a synthetic sequence: training data whose
        hidden pixels are scored against the true surface, with its normals and
        boundaries kept; a frame without ground truth is a :class:`DataError`).
    """

    TARGETS = ("raw", "truth")

    def __init__(self, base: Sequence, mode: HideMode, seed: int = 0, config: HideConfig | None = None,
                 target: str = "raw"):
        if target not in self.TARGETS:
            raise ConfigError(f"target must be one of {self.TARGETS}, got {target!r}")
        self.target = target
        self.base = base
        self.mode = mode
        self.seed = int(seed)
        self.config = config or HideConfig()
        if mode.kind == "transplant" and len(base) < 2:
            raise DataError(base.location, "transplanted holes need at least two frames (holes come from "
                                           "another frame of the sequence)")
        self.name = f"{base.name}[{mode.name},seed={self.seed}]"
        self.path = base.path

    @property
    def has_ground_truth(self) -> bool:
        return True if self.target == "raw" else self.base.has_ground_truth  # the full raw depth, or the base's

    @property
    def scene_mesh_path(self) -> Path | None:  # type: ignore[override]
        return None if self.target == "raw" else self.base.scene_mesh_path

    def __len__(self) -> int:
        return len(self.base)

    @property
    def timestamps(self) -> np.ndarray:
        return np.asarray(self.base.timestamps)

    @property
    def poses(self) -> np.ndarray:
        return np.asarray(self.base.poses)

    def donor(self, index: int) -> int | None:
        """The donor frame of frame ``index`` (kind ``transplant``), else None."""
        if self.mode.kind != "transplant":
            return None
        return donor_index(len(self.base), index, frame_rng(self.seed, self.mode, index),
                           self.config.transplant_min_gap)

    def hidden_mask(self, index: int, frame: Frame | None = None) -> np.ndarray:
        """The hidden pixels of frame ``index`` (its measured pixels only), (H, W) bool."""
        frame = self.base.load(index) if frame is None else frame
        depth = frame.depth
        cfg, mode = self.config, self.mode
        rng = frame_rng(self.seed, mode, index)
        width = depth.shape[1]
        if mode.kind == "range":
            return range_cut_mask(depth, float(mode.range_m))
        if mode.kind == "transplant":
            j = donor_index(len(self.base), index, rng, cfg.transplant_min_gap)
            donor = self.base.load(j).depth
            if donor.shape != depth.shape:
                raise DataError(self.base.location, f"frame {j} is {donor.shape[1]}x{donor.shape[0]}, frame "
                                                    f"{index} {depth.shape[1]}x{depth.shape[0]}")
            return transplant_mask(depth, donor)
        if mode.kind == "blobs":
            return blob_mask(depth, cfg.blob_rate, _scaled(cfg.blob_scale_px, width), rng)
        if mode.kind == "edges":
            return edge_mask(depth, _scaled(cfg.edge_band_px, width), cfg.edge_jump_rel, cfg.edge_dropout, rng)
        return grazing_mask(depth, frame.intrinsics, cfg.grazing_angle_deg, cfg.grazing_jitter_deg,
                            max(1, int(round(_scaled(cfg.normal_window_px, width)))), rng)

    def load(self, index: int) -> Frame:
        frame = self.base.load(index)
        raw = np.where(measured(frame.depth), frame.depth, np.float32(0.0)).astype(np.float32)
        hidden = self.hidden_mask(index, frame)
        depth = np.where(hidden, np.float32(0.0), raw).astype(np.float32)
        extras = {**frame.extras, "hidden": hidden}
        if self.target == "truth":
            if frame.depth_gt is None:
                raise DataError(self.base.location, f"frame {index} has no ground-truth depth (depth_gt) to keep "
                                                    "as the target of its hidden pixels")
            return replace(frame, depth=depth, hole_cause=None, extras=extras)
        return replace(frame, depth=depth, depth_gt=raw, normals_gt=None, boundary_gt=None, material=None,
                       hole_cause=None, extras=extras)
