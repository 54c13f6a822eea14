"""Min/max depth pyramids with validity status (DESIGN.md §3.4 step 1).

Level 0 is the image; level j pools 2^j x 2^j pixels. Each cell keeps the minimum and
maximum valid depth, the maximum sigma of its valid pixels, and a status:
:data:`NO_DATA` (no valid pixel), :data:`PARTLY_VALID` or :data:`FULLY_VALID` (every
pixel of the cell inside the image is valid), plus two flags: :data:`HAS_FREE_ONLY`
(some valid pixel is free space only) and :data:`HAS_SENSOR` (some valid pixel is not),
which the integrator needs when the map bounds free-space-only evidence. The integrator reads the pooled values of
an octant's image footprint in O(1) with :func:`query_rect_nb`; the answer is for a
superset of the footprint, hence conservative (min smaller, max larger, status never
"fully valid" or "no data" wrongly).

All levels are stored in one (n, 4) float32 array (one cache line holds a cell's four
values): columns :data:`Z_MIN`, :data:`Z_MAX`, :data:`S_MAX`, :data:`STATUS`;
``info[j] = (offset, height, width)`` locates level j.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pdcmap._numba import njit

NO_DATA = 0
PARTLY_VALID = 1
FULLY_VALID = 2
#: Bits of the status value above the validity (``status & VALIDITY``).
VALIDITY = 3
HAS_FREE_ONLY = 4
HAS_SENSOR = 8

Z_MIN, Z_MAX, S_MAX, STATUS = 0, 1, 2, 3


class DepthPyramid(NamedTuple):
    """Pooled depth and sigma of one frame.

    Attributes
    ----------
    cells : (n, 4) float32
        Per cell of all levels: minimum / maximum valid depth (m; inf / -inf where
        none), maximum sigma of the valid pixels (m; 0 where none), status (validity
        0, 1, 2 plus the flags ``HAS_FREE_ONLY`` and ``HAS_SENSOR``).
    info : (levels, 3) int64
        Per level: offset into ``cells``, height, width.
    """

    cells: np.ndarray
    info: np.ndarray

    @property
    def n_levels(self) -> int:
        return int(self.info.shape[0])

    def level(self, j: int) -> dict[str, np.ndarray]:
        """Level ``j`` as (h, w) images, for inspection and tests."""
        off, h, w = (int(v) for v in self.info[j])
        c = self.cells[off:off + h * w].reshape(h, w, 4)
        flags = c[..., STATUS].astype(np.uint8)
        return {"z_min": c[..., Z_MIN], "z_max": c[..., Z_MAX], "sigma_max": c[..., S_MAX],
                "status": flags & VALIDITY, "has_free_only": (flags & HAS_FREE_ONLY) != 0,
                "has_sensor": (flags & HAS_SENSOR) != 0}


def pyramid_shapes(height: int, width: int) -> np.ndarray:
    """(levels, 3) int64 table of (offset, h, w), down to a single cell."""
    rows = []
    off, h, w = 0, int(height), int(width)
    while True:
        rows.append((off, h, w))
        off += h * w
        if h == 1 and w == 1:
            break
        h, w = (h + 1) // 2, (w + 1) // 2
    return np.asarray(rows, dtype=np.int64)


@njit(cache=True, nogil=True)
def _build(image, info, cells):
    h0, w0 = image.shape[0], image.shape[1]
    inf = np.float32(np.inf)
    for v in range(h0):
        for u in range(w0):
            i = v * w0 + u
            z = image[v, u, 0]
            if z > 0.0:
                inv3 = image[v, u, 1]
                cells[i, Z_MIN] = z
                cells[i, Z_MAX] = z
                cells[i, S_MAX] = 1.0 / (3.0 * abs(inv3))
                cells[i, STATUS] = FULLY_VALID | (HAS_FREE_ONLY if inv3 < 0.0 else HAS_SENSOR)
            else:
                cells[i, Z_MIN] = inf
                cells[i, Z_MAX] = -inf
                cells[i, S_MAX] = 0.0
                cells[i, STATUS] = NO_DATA
    for j in range(1, info.shape[0]):
        po, ph, pw = info[j - 1, 0], info[j - 1, 1], info[j - 1, 2]
        off, h, w = info[j, 0], info[j, 1], info[j, 2]
        for a in range(h):
            for b in range(w):
                mn = inf
                mx = -inf
                sm = np.float32(0.0)
                n_full = 0
                n_none = 0
                n = 0
                flags = 0
                for da in range(2):
                    pa = 2 * a + da
                    if pa >= ph:
                        continue
                    for db in range(2):
                        pb = 2 * b + db
                        if pb >= pw:
                            continue
                        k = po + pa * pw + pb
                        n += 1
                        st = int(cells[k, STATUS])
                        flags |= st
                        st &= VALIDITY
                        if st == FULLY_VALID:
                            n_full += 1
                        elif st == NO_DATA:
                            n_none += 1
                        mn = min(mn, cells[k, Z_MIN])
                        mx = max(mx, cells[k, Z_MAX])
                        sm = max(sm, cells[k, S_MAX])
                i = off + a * w + b
                cells[i, Z_MIN] = mn
                cells[i, Z_MAX] = mx
                cells[i, S_MAX] = sm
                flags &= HAS_FREE_ONLY | HAS_SENSOR
                if n_full == n:
                    cells[i, STATUS] = FULLY_VALID | flags
                elif n_none == n:
                    cells[i, STATUS] = NO_DATA
                else:
                    cells[i, STATUS] = PARTLY_VALID | flags


def build_pyramid_packed(image: np.ndarray) -> DepthPyramid:
    """Pyramid of a packed (H, W, 2) float32 image of (depth, 1 / (3 sigma)).

    Depth is 0 where invalid; the second value may be negative (the integrator marks
    free-space-only pixels that way); sigma = 1 / (3 |value|) is pooled.
    """
    image = np.ascontiguousarray(image, dtype=np.float32)
    if image.ndim != 3 or image.shape[2] != 2:
        raise ValueError(f"expected an (H, W, 2) image, got shape {image.shape}")
    info = pyramid_shapes(image.shape[0], image.shape[1])
    cells = np.empty((int(info[-1, 0] + 1), 4), np.float32)
    _build(image, info, cells)
    return DepthPyramid(cells, info)


def build_pyramid(depth: np.ndarray, sigma: np.ndarray) -> DepthPyramid:
    """Min/max pyramid of a cleaned depth image.

    Parameters
    ----------
    depth : (H, W) float
        Depth in metres with every invalid pixel set to 0.
    sigma : (H, W) float
        Per-pixel sigma (m); read only where depth is valid.

    Returns
    -------
    DepthPyramid
    """
    depth = np.asarray(depth, dtype=np.float32)
    sigma = np.asarray(sigma, dtype=np.float32)
    if depth.ndim != 2 or sigma.shape != depth.shape:
        raise ValueError(f"depth and sigma must be equal-shaped 2-D images, got {depth.shape}, {sigma.shape}")
    with np.errstate(divide="ignore"):
        inv3 = np.where(depth > 0, 1.0 / (3.0 * sigma), 0.0).astype(np.float32)
    return build_pyramid_packed(np.stack([depth, inv3], axis=-1))


@njit(cache=True, nogil=True, inline="always")
def query_rect_nb(cells, info, u0, u1, v0, v1):
    """Pooled (status, z_min, z_max, sigma_max, flags) over pixels [u0, u1] x [v0, v1].

    The rectangle (inclusive, already clipped to the image) is covered by at most
    5 x 5 cells of the level whose cells are between a quarter and a half of its
    larger side; the result is for that superset. ``status`` is the validity alone,
    ``flags`` the union of the cells' ``HAS_FREE_ONLY`` and ``HAS_SENSOR``.
    """
    ext = max(u1 - u0 + 1, v1 - v0 + 1)
    j = 0
    while (2 << j) <= ext:  # j = floor(log2(ext))
        j += 1
    j -= 1
    if j < 0:
        j = 0
    if j >= info.shape[0]:
        j = info.shape[0] - 1
    off = info[j, 0]
    w = info[j, 2]
    a0 = v0 >> j
    a1 = v1 >> j
    b0 = u0 >> j
    b1 = u1 >> j
    mn = np.float32(np.inf)
    mx = np.float32(-np.inf)
    sm = np.float32(0.0)
    any_data = False
    all_full = True
    flags = 0
    for a in range(a0, a1 + 1):
        row = off + a * w
        for b in range(b0, b1 + 1):
            k = row + b
            st = int(cells[k, STATUS])
            flags |= st
            st &= VALIDITY
            if st != NO_DATA:
                any_data = True
                mn = min(mn, cells[k, Z_MIN])
                mx = max(mx, cells[k, Z_MAX])
                sm = max(sm, cells[k, S_MAX])
            if st != FULLY_VALID:
                all_full = False
    if all_full:
        st_out = FULLY_VALID
    elif any_data:
        st_out = PARTLY_VALID
    else:
        st_out = NO_DATA
    return st_out, mn, mx, sm, flags & (HAS_FREE_ONLY | HAS_SENSOR)
