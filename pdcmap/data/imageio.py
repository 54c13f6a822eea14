"""Reading and writing the images of RGB-D datasets, with validation.

Every reader checks what it gets and raises :class:`pdcmap.errors.DataError` naming the
file and the problem (missing, not an image, truncated, corrupt, wrong bit depth, wrong
size) instead of letting a ``None`` from OpenCV or a numpy broadcasting error surface
far away. Every writer encodes in memory and writes atomically (temporary file, then
rename), so an interrupted write never leaves a half-written image behind.

Conventions: colour images are ``(H, W, 3) uint8`` in RGB order; depth images are
``(H, W) float32`` metres with 0 = no measurement, stored on disk as ``uint16`` PNG
holding ``round(metres * depth_scale)``. The largest value, 65535
(:data:`SATURATED_DEPTH`), is what sensors and drivers write for a saturated or
invalid reading: it reads as no measurement (not as a wall at 13.1 m with the TUM scale),
with a warning giving the share of pixels affected (:class:`SaturatedDepthWarner`), and
is never written.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np

from pdcmap.errors import DataError
from pdcmap.io_utils import atomic_write_bytes

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"IEND\xaeB`\x82"
JPEG_SOI = b"\xff\xd8"
JPEG_EOI = b"\xff\xd9"

# Plausible range of the median valid depth of an indoor RGB-D frame (metres); outside
# it the depth scale is most likely wrong (e.g. millimetres read with scale 5000).
PLAUSIBLE_MEDIAN_DEPTH = (0.1, 20.0)

#: The uint16 maximum: a saturated or invalid depth reading, read as no measurement.
SATURATED_DEPTH = 65535


class DataWarning(UserWarning):
    """Something in a data set looks wrong but reading can go on (skipped frames,
    implausible depth scale, images that are not undistorted)."""


class SaturatedDepthWarner:
    """Warns the first time a sequence's depth images hold :data:`SATURATED_DEPTH`.

    One warner per sequence: the first frame with saturated pixels gives a
    :class:`DataWarning` with its share of such pixels; later frames are only counted
    (:attr:`frames`, :attr:`pixels`), so that a sequence of 1000 frames gives one
    warning, not 1000.
    """

    def __init__(self) -> None:
        self.frames = 0
        self.pixels = 0

    def check(self, raw: np.ndarray, where: str | Path | None) -> None:
        """Count the saturated pixels of raw uint16 depth ``raw`` read from ``where``
        (a file, or a description of the message) and warn for the first such frame."""
        n = int(np.count_nonzero(np.asarray(raw) == SATURATED_DEPTH))
        if n == 0:
            return
        self.frames += 1
        self.pixels += n
        if self.frames == 1:
            warnings.warn(
                f"{where}: {100.0 * n / raw.size:.1f} % of the depth pixels hold {SATURATED_DEPTH}, the uint16 "
                "maximum a sensor writes when saturated; they are read as no measurement (later frames of this "
                "sequence with such pixels are not reported)",
                DataWarning,
                stacklevel=4,
            )


# ----------------------------------------------------------------------------- reading
def read_image(path: str | Path) -> np.ndarray:
    """Read a PNG or JPEG file as stored (bit depth and channel count unchanged).

    Colour images are returned in RGB(A) channel order.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ndarray
        ``(H, W)`` or ``(H, W, C)``, dtype ``uint8`` or ``uint16``.

    Raises
    ------
    DataError
        If the file is missing, empty, not a PNG/JPEG, truncated or cannot be decoded.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DataError(path, "image file does not exist") from None
    except IsADirectoryError:
        raise DataError(path, "expected an image file, found a directory") from None
    except PermissionError:
        raise DataError(path, "permission denied: cannot read the image file") from None
    except OSError as exc:
        raise DataError(path, f"cannot read image file ({exc.strerror or exc})") from None
    return decode_image(data, path)


def decode_image(data: bytes, path: str | Path | None = None) -> np.ndarray:
    """Decode PNG or JPEG bytes (see :func:`read_image`); ``path`` names the source in errors."""
    if len(data) == 0:
        raise DataError(path, "image file is empty (0 bytes)")
    if data.startswith(PNG_SIGNATURE):
        if PNG_IEND not in data[-64:]:
            raise DataError(path, f"PNG file is truncated (no IEND chunk at the end; {len(data)} bytes)")
    elif data.startswith(JPEG_SOI):
        if JPEG_EOI not in data[-64:]:
            raise DataError(path, f"JPEG file is truncated (no end-of-image marker; {len(data)} bytes)")
    else:
        raise DataError(path, "not a PNG or JPEG image (bad file signature)")
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise DataError(path, "image file is corrupt (it could not be decoded)")
    if image.ndim == 3:
        if image.shape[2] == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        elif image.shape[2] == 4:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGBA)
    return image


def _check_shape(image: np.ndarray, shape: tuple[int, int] | None, path: Path, what: str) -> None:
    if shape is not None and tuple(image.shape[:2]) != tuple(shape):
        raise DataError(
            path,
            f"{what} is {image.shape[1]}x{image.shape[0]} pixels, expected "
            f"{shape[1]}x{shape[0]} (width x height)",
        )


def read_rgb(path: str | Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read an 8-bit colour image.

    Grey images are expanded to three channels and an alpha channel is dropped.

    Parameters
    ----------
    path : str or Path
    shape : (H, W), optional
        Expected image size; a mismatch raises :class:`DataError`.

    Returns
    -------
    ndarray, (H, W, 3) uint8, RGB order
    """
    path = Path(path)
    image = read_image(path)
    if image.dtype != np.uint8:
        raise DataError(path, f"colour image must be 8-bit, found {image.dtype.itemsize * 8}-bit")
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    elif image.shape[2] == 4:
        image = np.ascontiguousarray(image[:, :, :3])
    elif image.shape[2] != 3:
        raise DataError(path, f"colour image has {image.shape[2]} channels, expected 3")
    _check_shape(image, shape, path, "colour image")
    return image


def read_depth_png(path: str | Path, scale: float, shape: tuple[int, int] | None = None,
                   saturation: SaturatedDepthWarner | None = None) -> np.ndarray:
    """Read a 16-bit depth PNG as metres.

    Parameters
    ----------
    path : str or Path
    scale : float
        Stored units per metre (5000 for TUM, 4000 for Matterport, 1000 for millimetres).
    shape : (H, W), optional
        Expected image size; a mismatch raises :class:`DataError`.
    saturation : SaturatedDepthWarner, optional
        The sequence's warner (a reader passes one for all its frames, so that it warns
        once); without it, every image with saturated pixels warns.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres, 0 where the file holds 0 or :data:`SATURATED_DEPTH` (no
        measurement).

    Raises
    ------
    DataError
        Missing/corrupt/truncated file, an 8-bit or multi-channel image, wrong size.
    """
    path = Path(path)
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"depth scale must be a positive number, got {scale}")
    raw = read_uint16_png(path, shape=shape, what="depth image")
    (saturation or SaturatedDepthWarner()).check(raw, path)
    return decode_depth(raw, scale)


def read_uint16_png(path: str | Path, shape: tuple[int, int] | None = None, what: str = "image",
                    channels: int = 1) -> np.ndarray:
    """Read a 16-bit PNG with ``channels`` channels (1: (H, W), 3: (H, W, 3) RGB order)."""
    path = Path(path)
    raw = read_image(path)
    if raw.dtype == np.uint8:
        raise DataError(
            path,
            f"{what} is an 8-bit PNG; it must be 16-bit (uint16). An 8-bit image cannot "
            "hold metric values (was it saved as a visualisation?)",
        )
    if raw.dtype != np.uint16:
        raise DataError(path, f"{what} must be a 16-bit PNG, found dtype {raw.dtype}")
    found = 1 if raw.ndim == 2 else raw.shape[2]
    if found != channels:
        raise DataError(path, f"{what} has {found} channel(s), expected {channels}")
    _check_shape(raw, shape, path, what)
    return raw


def read_uint8_png(path: str | Path, shape: tuple[int, int] | None = None, what: str = "label image") -> np.ndarray:
    """Read a single-channel 8-bit PNG (label images: boundaries, hole causes)."""
    path = Path(path)
    raw = read_image(path)
    if raw.dtype != np.uint8 or raw.ndim != 2:
        raise DataError(path, f"{what} must be a single-channel 8-bit PNG, found "
                              f"{raw.dtype.itemsize * 8}-bit with {1 if raw.ndim == 2 else raw.shape[2]} channel(s)")
    _check_shape(raw, shape, path, what)
    return raw


# ----------------------------------------------------------------------- depth helpers
def encode_depth(depth: np.ndarray, scale: float) -> np.ndarray:
    """Quantise metric depth to the ``uint16`` PNG convention.

    Non-finite, non-positive and unrepresentable (>= 65535 / scale) depths become 0
    (no measurement): clipping them to the largest value would invent a surface. 65535
    itself is never written: it means a saturated reading (:data:`SATURATED_DEPTH`).

    Parameters
    ----------
    depth : ndarray, (H, W) float
        Metres.
    scale : float
        Stored units per metre.

    Returns
    -------
    ndarray, (H, W) uint16
    """
    d = np.asarray(depth, dtype=np.float64) * float(scale)
    good = np.isfinite(d) & (d > 0) & (d < SATURATED_DEPTH - 0.5)
    out = np.zeros(d.shape, dtype=np.uint16)
    out[good] = np.rint(d[good]).astype(np.uint16)
    return out


def decode_depth(raw: np.ndarray, scale: float) -> np.ndarray:
    """Inverse of :func:`encode_depth`: ``uint16`` units to float32 metres, 0 where
    ``raw`` is 0 or :data:`SATURATED_DEPTH` (no measurement)."""
    raw = np.asarray(raw)
    depth = (raw.astype(np.float32) / np.float32(scale)).astype(np.float32)
    depth[raw == SATURATED_DEPTH] = 0.0
    return depth


def encode_normals(normals: np.ndarray) -> np.ndarray:
    """Quantise unit normals to ``uint16``: ``v = round((n + 1) / 2 * 65535)``.

    Pixels whose normal is zero or non-finite (no surface) become ``(0, 0, 0)``, which no
    unit normal maps to.

    Parameters
    ----------
    normals : ndarray, (H, W, 3) float

    Returns
    -------
    ndarray, (H, W, 3) uint16
    """
    n = np.asarray(normals, dtype=np.float32)
    finite = np.isfinite(n).all(axis=-1)
    none = ~finite | ~(n != 0).any(axis=-1)
    n = np.where(finite[..., None], n, np.float32(0.0))
    v = np.rint((np.clip(n, -1.0, 1.0) + np.float32(1.0)) * np.float32(32767.5)).astype(np.uint16)
    v[none] = 0
    return v


def decode_normals(raw: np.ndarray) -> np.ndarray:
    """Inverse of :func:`encode_normals`; ``(0, 0, 0)`` decodes to a zero normal."""
    raw = np.asarray(raw)
    n = (raw.astype(np.float32) / np.float32(65535.0) * np.float32(2.0) - np.float32(1.0)).astype(np.float32)
    n[np.all(raw == 0, axis=-1)] = 0.0
    return n


def median_valid_depth(depth: np.ndarray) -> float:
    """Median of the valid (finite, > 0) depths in metres; NaN if there are none."""
    d = np.asarray(depth)
    valid = d[np.isfinite(d) & (d > 0)]
    return float(np.median(valid)) if valid.size else float("nan")


def check_depth_scale(depth: np.ndarray, path: str | Path | None, scale: float,
                      plausible: tuple[float, float] = PLAUSIBLE_MEDIAN_DEPTH) -> bool:
    """Warn (:class:`DataWarning`) if the median depth is implausible for indoor data.

    Returns ``True`` if the scale looks plausible (or there is no valid depth).
    """
    median = median_valid_depth(depth)
    if not np.isfinite(median):
        return True
    lo, hi = plausible
    if median > hi or median < lo:
        hint = "too far" if median > hi else "too close"
        warnings.warn(
            f"{path}: median depth {median:.3g} m is implausible ({hint}; expected "
            f"{lo}-{hi} m) with depth scale {scale:g}; is the depth scale right?",
            DataWarning,
            stacklevel=3,
        )
        return False
    return True


# ----------------------------------------------------------------------------- writing
def _encode_png(image: np.ndarray, path: Path, compression: int) -> bytes:
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, int(compression)])
    if not ok:  # pragma: no cover - OpenCV fails only on unsupported dtypes/shapes
        raise DataError(path, f"could not encode a {image.dtype} image of shape {image.shape} as PNG")
    return buf.tobytes()


def write_png(path: str | Path, image: np.ndarray, compression: int = 1) -> None:
    """Write a ``uint8``/``uint16`` image (grey, or RGB order) as PNG, atomically."""
    path = Path(path)
    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{path}: PNG images must be uint8 or uint16, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    elif image.ndim != 2:
        raise ValueError(f"{path}: expected (H, W) or (H, W, 3), got shape {image.shape}")
    atomic_write_bytes(path, _encode_png(np.ascontiguousarray(image), path, compression))


def write_rgb(path: str | Path, rgb: np.ndarray) -> None:
    """Write an ``(H, W, 3) uint8`` RGB image as PNG, atomically."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"{path}: rgb must be (H, W, 3) uint8, got {rgb.dtype} {rgb.shape}")
    write_png(path, rgb)


def write_depth_png(path: str | Path, depth: np.ndarray, scale: float) -> None:
    """Write metric depth as a ``uint16`` PNG (``round(metres * scale)``), atomically."""
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"{path}: depth must be (H, W), got shape {depth.shape}")
    write_png(path, encode_depth(depth, scale))


def write_normals_png(path: str | Path, normals: np.ndarray) -> None:
    """Write ``(H, W, 3)`` unit normals as a 3-channel ``uint16`` PNG, atomically."""
    normals = np.asarray(normals)
    if normals.ndim != 3 or normals.shape[2] != 3:
        raise ValueError(f"{path}: normals must be (H, W, 3), got shape {normals.shape}")
    write_png(path, encode_normals(normals))


# ------------------------------------------------------------------------- undistortion
class Undistorter:
    """Removes lens distortion (OpenCV ``k1 k2 p1 p2 k3`` model) from RGB-D frames.

    Colour is resampled bilinearly; depth with nearest-neighbour lookups so that depths
    are never blended across object edges (which would create phantom surfaces).
    Depth is assumed registered to the colour camera, as in TUM RGB-D.

    Parameters
    ----------
    K : ndarray, (3, 3)
        Camera matrix of the distorted images; the undistorted images keep it.
    dist : sequence of float
        ``k1, k2, p1, p2[, k3]``.
    size : (W, H)
        Image size in pixels.
    """

    def __init__(self, K: np.ndarray, dist, size: tuple[int, int]):
        self.K = np.asarray(K, dtype=np.float64)
        self.dist = np.asarray(dist, dtype=np.float64)
        self.size = (int(size[0]), int(size[1]))
        self.map1, self.map2 = cv2.initUndistortRectifyMap(
            self.K, self.dist, None, self.K, self.size, cv2.CV_32FC1)

    def rgb(self, image: np.ndarray) -> np.ndarray:
        """Undistort a colour image."""
        return cv2.remap(image, self.map1, self.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def depth(self, depth: np.ndarray) -> np.ndarray:
        """Undistort a depth image (nearest neighbour; 0 outside the source image)."""
        return cv2.remap(depth, self.map1, self.map2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0)
