"""Classical depth-completion baselines with a heuristic uncertainty.

Three hand-crafted methods, evaluated on the same pixels as the network:

- ``'nearest'``: every empty pixel takes the depth of the nearest measured pixel
  (Euclidean distance in the image; the simplest fill there is, and the floor any
  completion must beat).

- ``'ipbasic'``: the morphological fill of Ku et al. 2018 ("In defense of classical
  image processing: fast depth completion on the CPU", IP-Basic), tuned for indoor
  ranges: invert depth against a constant above the indoor range (so that dilation
  prefers the nearer surface), dilate with a diamond kernel, close small holes, fill
  the remaining empty pixels with growing full kernels, median and bilateral (or
  Gaussian) blur, re-invert. Raw measurements are kept as they are by default: indoor
  sensors return dense depth, and blurring it only smears edges.
- ``'telea'``: OpenCV's fast-marching inpainting (Telea 2004) applied to the depth
  image (as uint16 fixed point scaled to the deepest value: OpenCV's float path is
  inaccurate).

All give a heuristic standard deviation (:class:`HeuristicSigma`): a sensor-noise
term growing with depth, plus terms growing with the lateral distance to the nearest
raw measurement (in metres at the filled depth) and with the local depth range (depth
edges are where fills go wrong), so that they get an AUSE too.

Every method has the pipeline's interface ``complete(rgb, depth) -> (depth, sigma)``;
:func:`get_baseline` builds one by name from :data:`BASELINES`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

# Kernels of IP-Basic (Ku et al. 2018, depth_map_utils.py), 1 = part of the kernel.
_CROSS_5 = np.array(
    [[0, 0, 1, 0, 0], [0, 0, 1, 0, 0], [1, 1, 1, 1, 1], [0, 0, 1, 0, 0], [0, 0, 1, 0, 0]], np.uint8
)
_DIAMOND_5 = np.array(
    [[0, 0, 1, 0, 0], [0, 1, 1, 1, 0], [1, 1, 1, 1, 1], [0, 1, 1, 1, 0], [0, 0, 1, 0, 0]], np.uint8
)
_DIAMOND_7 = np.array(
    [
        [0, 0, 0, 1, 0, 0, 0],
        [0, 0, 1, 1, 1, 0, 0],
        [0, 1, 1, 1, 1, 1, 0],
        [1, 1, 1, 1, 1, 1, 1],
        [0, 1, 1, 1, 1, 1, 0],
        [0, 0, 1, 1, 1, 0, 0],
        [0, 0, 0, 1, 0, 0, 0],
    ],
    np.uint8,
)
DILATION_KERNELS = {
    "cross5": _CROSS_5,
    "diamond5": _DIAMOND_5,
    "diamond7": _DIAMOND_7,
    "full3": np.ones((3, 3), np.uint8),
    "full5": np.ones((5, 5), np.uint8),
}


def _full(size: int) -> np.ndarray:
    return np.ones((int(size), int(size)), np.uint8)


def check_depth_input(rgb: np.ndarray | None, depth: np.ndarray) -> np.ndarray:
    """Validate a ``(rgb, depth)`` pair; return depth as float32 with invalid = 0.

    Raises
    ------
    ValueError
        If depth is not a 2-D image or rgb is not ``(H, W, 3)`` of the same size.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image, got shape {depth.shape}")
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape[:2] != depth.shape or (rgb.ndim == 3 and rgb.shape[2] != 3) or rgb.ndim not in (2, 3):
            raise ValueError(f"rgb shape {rgb.shape} does not match depth shape {depth.shape}")
    depth = depth.astype(np.float32, copy=True)
    with np.errstate(invalid="ignore"):
        depth[~(np.isfinite(depth) & (depth > 0))] = 0.0
    return depth


@dataclass
class HeuristicSigma:
    """A hand-made standard deviation for classical fills, in metres.

    ``sigma = base + k_depth * z^2 + k_distance * d_m + k_edge * range_z``, where ``z`` is
    the completed depth, ``d_m = d_px * z / focal_px`` the lateral distance (metres at
    depth ``z``) to the nearest raw measurement, and ``range_z`` the max - min of the
    completed depth in a square window around the pixel: small (``edge_window``) at
    measured pixels, where only flying pixels right at an edge are wrong, and wide
    (``fill_edge_window``) at filled ones, where a fill that meets a depth edge
    anywhere nearby may have continued the wrong surface. (On synthetic office and
    kitchen frames at 320x240 the wide window lowers Telea's hole AUSE from 0.63 to 0.28,
    random being 0.83; the coefficients themselves matter little.)

    Attributes
    ----------
    base : float
        Floor in metres.
    k_depth : float
        Quadratic sensor-noise coefficient (1/m), as the TUM sensor model.
    k_distance : float
        Metres of sigma per metre of lateral gap to the nearest measurement.
    k_edge : float
        Share of the local depth range added.
    edge_window, fill_edge_window : int
        Odd window sizes in pixels at 320 pixels image width (scaled with the width) for
        the local range at measured and at filled pixels.
    focal_px : float or None
        Focal length in pixels; None = the Kinect-like 525 px at 640 wide, scaled to the
        image width.
    """

    base: float = 0.005
    k_depth: float = 0.0025
    k_distance: float = 0.3
    k_edge: float = 0.25
    edge_window: int = 3
    fill_edge_window: int = 21
    focal_px: float | None = None

    def _local_range(self, z: np.ndarray, filled: np.ndarray, window: int) -> np.ndarray:
        size = max(3, int(round(window * z.shape[1] / 320.0)) | 1)
        kernel = _full(size)
        # Over filled pixels only: empty pixels must not look like edges.
        hi = cv2.dilate(np.where(filled, z, 0.0).astype(np.float32), kernel)
        lo = cv2.erode(np.where(filled, z, np.inf).astype(np.float32), kernel)
        return np.where(filled, hi - np.minimum(lo, z), 0.0)

    def __call__(self, completed: np.ndarray, raw_valid: np.ndarray, distance_px: np.ndarray) -> np.ndarray:
        """Sigma image ``(H, W) float32`` (inf where nothing was filled)."""
        z = completed.astype(np.float32)
        filled = z > 0
        focal = self.focal_px if self.focal_px is not None else 525.0 * z.shape[1] / 640.0
        distance_m = distance_px.astype(np.float32) * z / np.float32(focal)
        local_range = np.where(raw_valid, self._local_range(z, filled, self.edge_window),
                               self._local_range(z, filled, self.fill_edge_window))
        sigma = self.base + self.k_depth * z**2 + self.k_distance * distance_m + self.k_edge * local_range
        return np.where(filled, sigma, np.inf).astype(np.float32)


def _nearest_fill(depth: np.ndarray, empty: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
    """Fill ``empty`` pixels of ``depth`` with the value of the nearest non-empty pixel."""
    if not empty.any() or empty.all():
        return depth
    if indices is None:
        indices = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
    out = depth.copy()
    out[empty] = depth[indices[0][empty], indices[1][empty]]
    return out


class _Baseline:
    """Shared plumbing: input checks, nearest-measurement distances, batch helper."""

    name = "baseline"

    def __init__(self, sigma: HeuristicSigma | None = None):
        self.sigma_model = sigma if sigma is not None else HeuristicSigma()

    def _fill(self, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def complete(self, rgb: np.ndarray | None, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Complete one depth image.

        Parameters
        ----------
        rgb : ndarray, (H, W, 3) uint8, or None
            Colour image (unused by the classical methods; checked for size).
        depth : ndarray, (H, W) float
            Raw depth in metres; 0 or NaN = no measurement.

        Returns
        -------
        depth_completed : ndarray, (H, W) float32
            Metres; every pixel is filled unless the input has no measurement at all
            (then all zeros).
        sigma : ndarray, (H, W) float32
            Heuristic standard deviation in metres (inf where nothing was filled).
        """
        depth = check_depth_input(rgb, depth)
        valid = depth > 0
        if not valid.any():
            return np.zeros_like(depth), np.full(depth.shape, np.inf, np.float32)
        distance, indices = ndimage.distance_transform_edt(~valid, return_indices=True)
        completed = self._fill(depth, valid)
        empty = ~(np.isfinite(completed) & (completed > 0))
        if empty.any():
            # Whatever the method could not reach takes the nearest raw measurement.
            completed = completed.copy()
            completed[empty] = depth[indices[0][empty], indices[1][empty]]
        completed = completed.astype(np.float32)
        return completed, self.sigma_model(completed, valid, distance)

    def complete_batch(
        self, rgbs: list[np.ndarray | None], depths: list[np.ndarray]
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`complete` on each pair; returns a list of ``(depth, sigma)``."""
        return [self.complete(rgb, depth) for rgb, depth in zip(rgbs, depths)]

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


@dataclass
class IPBasicConfig:
    """Settings of the indoor IP-Basic fill (kernel sizes in pixels at 640x480).

    Attributes
    ----------
    max_depth : float
        Inversion constant in metres (``inverted = max_depth - depth``); raised
        automatically above the deepest measurement. 20 m covers indoor rooms.
    dilation_kernel : str
        First dilation, one of :data:`DILATION_KERNELS`.
    closing_size : int
        Full kernel of the hole-closing step.
    small_fill_size : int
        Full kernel filling the empty pixels left after closing.
    large_fill_size : int
        Full kernel of the large fill, repeated until no pixel is empty (indoor holes on
        shiny or dark surfaces can be far wider than one kernel).
    max_large_fill_iterations : int
        Cap on the repeats (what is still empty takes the nearest measurement).
    median_size : int
        Median blur (3 or 5; 0 = off).
    blur : {'bilateral', 'gaussian', 'none'}
    bilateral_sigma_depth, bilateral_sigma_space : float
        Bilateral filter widths (metres, pixels).
    keep_valid : bool
        Return the raw measurement where there is one.
    scale_kernels : bool
        Scale kernel sizes with the image width relative to 640 pixels.
    """

    max_depth: float = 20.0
    dilation_kernel: str = "diamond5"
    closing_size: int = 5
    small_fill_size: int = 7
    large_fill_size: int = 31
    max_large_fill_iterations: int = 40
    median_size: int = 5
    blur: str = "bilateral"
    bilateral_sigma_depth: float = 0.1
    bilateral_sigma_space: float = 2.0
    keep_valid: bool = True
    scale_kernels: bool = True

    def __post_init__(self) -> None:
        if self.dilation_kernel not in DILATION_KERNELS:
            raise ValueError(f"dilation_kernel must be one of {sorted(DILATION_KERNELS)}, got {self.dilation_kernel!r}")
        if self.blur not in ("bilateral", "gaussian", "none"):
            raise ValueError(f"blur must be 'bilateral', 'gaussian' or 'none', got {self.blur!r}")
        if self.median_size not in (0, 3, 5):
            raise ValueError(f"median_size must be 0, 3 or 5, got {self.median_size}")
        if self.max_depth <= 0:
            raise ValueError(f"max_depth must be positive, got {self.max_depth}")


class IPBasic(_Baseline):
    """Morphological depth fill in the style of Ku et al. 2018 (IP-Basic), indoor-tuned.

    Parameters
    ----------
    config : IPBasicConfig, optional
    sigma : HeuristicSigma, optional
    """

    name = "ipbasic"

    def __init__(self, config: IPBasicConfig | None = None, sigma: HeuristicSigma | None = None):
        super().__init__(sigma)
        self.config = config if config is not None else IPBasicConfig()

    def _size(self, size: int, width: int) -> int:
        if not self.config.scale_kernels:
            return int(size)
        scaled = int(round(size * width / 640.0))
        return max(3, scaled | 1)  # odd, at least 3

    def _fill(self, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
        cfg = self.config
        width = depth.shape[1]
        # Inversion makes dilation (a max filter) prefer the nearer surface; valid
        # inverted values are >= 1 so "empty" (0) stays unambiguous.
        top = max(cfg.max_depth, float(depth.max()) + 1.0)
        inv = np.where(valid, top - depth, 0.0).astype(np.float32)
        inv = cv2.dilate(inv, DILATION_KERNELS[cfg.dilation_kernel])
        inv = cv2.morphologyEx(inv, cv2.MORPH_CLOSE, _full(self._size(cfg.closing_size, width)))
        empty = inv < 0.1
        dilated = cv2.dilate(inv, _full(self._size(cfg.small_fill_size, width)))
        inv[empty] = dilated[empty]
        large = _full(self._size(cfg.large_fill_size, width))
        for _ in range(cfg.max_large_fill_iterations):
            empty = inv < 0.1
            if not empty.any():
                break
            dilated = cv2.dilate(inv, large)
            inv[empty] = dilated[empty]
        empty = inv < 0.1
        if empty.any():
            inv = _nearest_fill(inv, empty)
        if cfg.median_size:
            inv = cv2.medianBlur(inv, cfg.median_size)
        if cfg.blur == "bilateral":
            inv = cv2.bilateralFilter(inv, 5, cfg.bilateral_sigma_depth, cfg.bilateral_sigma_space)
        elif cfg.blur == "gaussian":
            inv = cv2.GaussianBlur(inv, (5, 5), 0)
        out = np.where(inv > 0.1, top - inv, 0.0).astype(np.float32)
        if cfg.keep_valid:
            out[valid] = depth[valid]
        return out

    def __repr__(self) -> str:
        return f"IPBasic({self.config})"


@dataclass
class TeleaConfig:
    """Settings of the Telea inpainting baseline.

    Attributes
    ----------
    radius : float
        Inpainting neighbourhood radius in pixels at 640 wide (scaled with the width).
    keep_valid : bool
        Return the raw measurement where there is one (Telea never changes them anyway).
    """

    radius: float = 5.0
    keep_valid: bool = True

    def __post_init__(self) -> None:
        if self.radius <= 0:
            raise ValueError(f"radius must be positive, got {self.radius}")


class TeleaInpaint(_Baseline):
    """OpenCV fast-marching inpainting (Telea 2004) of the depth image in metres.

    Parameters
    ----------
    config : TeleaConfig, optional
    sigma : HeuristicSigma, optional
    """

    name = "telea"

    def __init__(self, config: TeleaConfig | None = None, sigma: HeuristicSigma | None = None):
        super().__init__(sigma)
        self.config = config if config is not None else TeleaConfig()

    def _fill(self, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
        radius = max(1.0, self.config.radius * depth.shape[1] / 640.0)
        mask = (~valid).astype(np.uint8)
        # OpenCV's float32 path of Telea adds errors of order 1 (unit-scale arithmetic),
        # its uint16 path is exact to a step: scale the deepest value to ~60000 steps.
        scale = 60000.0 / float(depth.max())
        fixed = np.round(depth * scale).astype(np.uint16)
        out = cv2.inpaint(fixed, mask, radius, cv2.INPAINT_TELEA).astype(np.float32) / np.float32(scale)
        if self.config.keep_valid:
            out[valid] = depth[valid]
        return out

    def __repr__(self) -> str:
        return f"TeleaInpaint({self.config})"


class NearestFill(_Baseline):
    """Nearest-measurement fill: each empty pixel takes the depth of the nearest measured
    pixel (ties broken as :func:`scipy.ndimage.distance_transform_edt` does).

    Parameters
    ----------
    sigma : HeuristicSigma, optional
    """

    name = "nearest"

    def _fill(self, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
        return _nearest_fill(depth, ~valid)


BASELINES: dict[str, type[_Baseline]] = {"ipbasic": IPBasic, "nearest": NearestFill, "telea": TeleaInpaint}


def get_baseline(name: str, **kwargs) -> _Baseline:
    """Build the baseline registered under ``name`` (see :data:`BASELINES`).

    Raises
    ------
    ValueError
        For an unknown name, listing the known ones.
    """
    key = name.strip().lower()
    if key not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; known: {', '.join(sorted(BASELINES))}")
    return BASELINES[key](**kwargs)
