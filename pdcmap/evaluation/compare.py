"""Correct and incorrect free space of a map against a reference map (DESIGN.md §3.7).

A voxel is *free* in an evaluated map when its occupancy probability is below 0.04 %
(log-odds o < -7.82) and free in the reference map when below 3 % (o < -3.48).
*Correct* free space is the volume free in both; *incorrect* free space the volume free
in the evaluated map but not in the reference (occupied or unknown there). Coarse cells
count at their true size.

Method (exact, no resampling): both maps are octrees over the same voxel grid, so each
leaf is an aligned cube of 2^k voxels. In Morton (Z-order) numbering of the finest
voxels an aligned cube of edge ``s`` at corner ``c`` is the contiguous code interval
``[morton(c), morton(c) + s^3)``. The free leaves of one map thus become a sorted set of
disjoint intervals, and the voxel count of the intersection of two such sets is one
linear merge (numba), whatever the leaf sizes on either side.

:class:`FreeSpaceTracker` gives the same numbers for two maps as they are being built,
recounting only the parts of the maps that changed since it was last asked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pdcmap._numba import njit
from pdcmap.errors import ConfigError
from pdcmap.mapping.sensor_model import probability_to_log_odds
from pdcmap.mapping.volumes import BELOW, free_overlap

#: Free-space probability thresholds of the protocol.
FREE_PROB_EVALUATED = 0.0004
FREE_PROB_REFERENCE = 0.03

# Morton codes interleave 3 x 20 bits into an int64 (maps up to 2^20 voxels a side).
_MAX_COORD_BITS = 20


def prob_to_log_odds(p: float) -> float:
    """Log-odds ``log(p / (1 - p))`` of a probability ``0 < p < 1``."""
    if not 0.0 < p < 1.0:
        raise ConfigError(f"a probability threshold must lie in (0, 1), got {p}")
    return probability_to_log_odds(p)


@njit(cache=True, nogil=True, inline="always")
def _spread_bits_nb(v):
    # Insert two zero bits between each of the low 21 bits of v (int64).
    v = v & 0x1FFFFF
    v = (v | (v << 32)) & 0x1F00000000FFFF
    v = (v | (v << 16)) & 0x1F0000FF0000FF
    v = (v | (v << 8)) & 0x100F00F00F00F00F
    v = (v | (v << 4)) & 0x10C30C30C30C30C3
    v = (v | (v << 2)) & 0x1249249249249249
    return v


@njit(cache=True, nogil=True)
def _morton_nb(coords):
    out = np.empty(coords.shape[0], np.int64)
    for i in range(coords.shape[0]):
        out[i] = (_spread_bits_nb(coords[i, 0]) | (_spread_bits_nb(coords[i, 1]) << 1)
                  | (_spread_bits_nb(coords[i, 2]) << 2))
    return out


@njit(cache=True, nogil=True)
def _free_leaf_intervals_nb(coords, size, log_odds, observed, threshold, shift):
    """Morton start and voxel count of every free leaf (observed, o < threshold), plus
    a code: 0 ok, 1 a size not a power of two, 2 a cube not aligned to its size,
    3 a cube outside [0, 2^20)."""
    n = coords.shape[0]
    count = 0
    for i in range(n):
        if observed[i] and log_odds[i] < threshold:
            count += 1
    start = np.empty(count, np.int64)
    length = np.empty(count, np.int64)
    bad = 0
    k = 0
    for i in range(n):
        if not (observed[i] and log_odds[i] < threshold):
            continue
        s = size[i]
        x = coords[i, 0] + shift[0]
        y = coords[i, 1] + shift[1]
        z = coords[i, 2] + shift[2]
        if s <= 0 or (s & (s - 1)) != 0:
            bad = 1
        elif x % s != 0 or y % s != 0 or z % s != 0:
            bad = 2
        elif x < 0 or y < 0 or z < 0 or x + s > (1 << 20) or y + s > (1 << 20) or z + s > (1 << 20):
            bad = 3
        start[k] = _spread_bits_nb(x) | (_spread_bits_nb(y) << 1) | (_spread_bits_nb(z) << 2)
        length[k] = s * s * s
        k += 1
    return start, length, bad


@njit(cache=True, nogil=True)
def _intersection_nb(a_start, a_len, b_start, b_len):
    """Total overlap (voxels) of two sorted sets of disjoint intervals: a linear merge."""
    i = 0
    j = 0
    total = 0
    while i < a_start.shape[0] and j < b_start.shape[0]:
        a0 = a_start[i]
        a1 = a0 + a_len[i]
        b0 = b_start[j]
        b1 = b0 + b_len[j]
        lo = a0 if a0 > b0 else b0
        hi = a1 if a1 < b1 else b1
        if hi > lo:
            total += hi - lo
        if a1 <= b1:
            i += 1
        else:
            j += 1
    return total


def morton_encode(coords: np.ndarray) -> np.ndarray:
    """Morton (Z-order) codes of non-negative integer voxel coordinates.

    Parameters
    ----------
    coords : ndarray, (N, 3) int
        Voxel coordinates, each in ``[0, 2^20)``.

    Returns
    -------
    ndarray, (N,) int64
    """
    coords = np.ascontiguousarray(np.asarray(coords, dtype=np.int64).reshape(-1, 3))
    if coords.size and (coords.min() < 0 or coords.max() >= (1 << _MAX_COORD_BITS)):
        raise ValueError(
            f"voxel coordinates must lie in [0, 2^{_MAX_COORD_BITS}), got "
            f"[{coords.min()}, {coords.max()}]"
        )
    return _morton_nb(coords)


@dataclass
class FreeIntervals:
    """The free leaves of a map as sorted, disjoint Morton-code intervals.

    Attributes
    ----------
    start : ndarray, (K,) int64
        First finest-voxel Morton code of each free leaf, ascending.
    length : ndarray, (K,) int64
        Number of finest voxels of each leaf (``size^3``).
    voxel_size : float
        Edge of a finest voxel (m).
    """

    start: np.ndarray
    length: np.ndarray
    voxel_size: float

    @property
    def voxels(self) -> int:
        """Total number of free finest voxels."""
        return int(self.length.sum())

    @property
    def volume_m3(self) -> float:
        """Free volume (m^3)."""
        return self.voxels * float(self.voxel_size) ** 3

    def intersection_voxels(self, other: "FreeIntervals") -> int:
        """Number of finest voxels free in both interval sets."""
        if self.start.size == 0 or other.start.size == 0:
            return 0
        return int(_intersection_nb(self.start, self.length, other.start, other.length))


def _leaves_of(obj: Any) -> Any:
    return obj.leaves() if hasattr(obj, "leaves") and callable(obj.leaves) else obj


def free_intervals(leaves: Any, threshold_log_odds: float, voxel_size: float,
                   shift: np.ndarray | None = None) -> FreeIntervals:
    """Free leaves (observed, ``o < threshold_log_odds``) as Morton intervals.

    Parameters
    ----------
    leaves : Leaves
        ``OccupancyMap.leaves()``: ``coords`` (N, 3) int64 min corners in finest-voxel
        units, ``size`` (N,) int64 edges in voxels (powers of two, cubes aligned to
        their size), ``log_odds`` (N,), ``observed`` (N,).
    threshold_log_odds : float
        Free when strictly below this log-odds.
    voxel_size : float
        Finest voxel edge (m).
    shift : ndarray, (3,) int, optional
        Added to every coordinate first (a multiple of the largest leaf size, so that
        negative coordinates become non-negative without breaking alignment).
    """
    coords = np.ascontiguousarray(np.asarray(leaves.coords, dtype=np.int64).reshape(-1, 3))
    size = np.ascontiguousarray(np.asarray(leaves.size, dtype=np.int64).reshape(-1))
    o = np.ascontiguousarray(np.asarray(leaves.log_odds, dtype=np.float64).reshape(-1))
    observed = np.ascontiguousarray(np.asarray(leaves.observed, dtype=np.bool_).reshape(-1))
    shift = np.zeros(3, np.int64) if shift is None else np.asarray(shift, dtype=np.int64).reshape(3)
    start, length, bad = _free_leaf_intervals_nb(coords, size, o, observed, float(threshold_log_odds), shift)
    if bad == 1:
        raise ValueError("leaf sizes must be powers of two")
    if bad == 2:
        raise ValueError("leaves must be cubes aligned to their own size")
    if bad == 3:
        raise ValueError(f"leaf coordinates must lie in [0, 2^{_MAX_COORD_BITS})")
    order = np.argsort(start)  # starts are distinct: no need for a stable sort
    return FreeIntervals(start=start[order], length=length[order], voxel_size=float(voxel_size))


@dataclass
class FreeSpaceComparison:
    """Free-space volumes of an evaluated map against a reference map (m^3)."""

    correct_free_m3: float
    incorrect_free_m3: float
    evaluated_free_m3: float
    reference_free_m3: float

    def as_dict(self) -> dict[str, float]:
        return {
            "correct_free_m3": self.correct_free_m3,
            "incorrect_free_m3": self.incorrect_free_m3,
            "evaluated_free_m3": self.evaluated_free_m3,
            "reference_free_m3": self.reference_free_m3,
        }


def _grid_of(obj: Any) -> tuple[float, np.ndarray] | None:
    if hasattr(obj, "voxel_size") and hasattr(obj, "origin"):
        return float(obj.voxel_size), np.asarray(obj.origin, dtype=np.float64).reshape(3)
    return None


def check_same_grid(a: Any, b: Any) -> None:
    """Raise :class:`ConfigError` unless two maps share voxel size and origin."""
    ga, gb = _grid_of(a), _grid_of(b)
    if ga is None or gb is None:
        return
    if not np.isclose(ga[0], gb[0], rtol=1e-9, atol=0):
        raise ConfigError(f"maps have different voxel sizes ({ga[0]} m and {gb[0]} m)")
    if not np.allclose(ga[1], gb[1], rtol=0, atol=1e-6 * ga[0]):
        raise ConfigError(f"maps have different origins ({ga[1].tolist()} and {gb[1].tolist()})")


def common_shift(*leaves_list: Any) -> np.ndarray | None:
    """A shift, a multiple of every leaf size, that makes all coordinates non-negative.

    Returns None when no shift is needed (the usual case: map-frame coordinates).
    """
    lo = np.zeros(3, dtype=np.int64)
    biggest = 1
    for leaves in leaves_list:
        coords = np.asarray(leaves.coords, dtype=np.int64).reshape(-1, 3)
        if coords.size:
            lo = np.minimum(lo, coords.min(axis=0))
            biggest = max(biggest, int(np.asarray(leaves.size).max()))
    if np.all(lo >= 0):
        return None
    return (-np.floor_divide(lo, biggest)) * biggest


def compare_free_space(evaluated: Any, reference: Any, *,
                       evaluated_prob: float = FREE_PROB_EVALUATED,
                       reference_prob: float = FREE_PROB_REFERENCE,
                       voxel_size: float | None = None) -> FreeSpaceComparison:
    """Correct and incorrect free space of ``evaluated`` against ``reference``.

    Parameters
    ----------
    evaluated, reference : OccupancyMap or Leaves or FreeIntervals
        Maps on the same voxel grid (same voxel size and origin), their ``leaves()``, or
        free intervals already computed at the right threshold (to reuse the reference
        across strategies).
    evaluated_prob, reference_prob : float
        Free when the occupancy probability is below these (DESIGN §3.7: 0.04 % and 3 %).
    voxel_size : float, optional
        Finest voxel edge (m); taken from the maps when they carry it.

    Returns
    -------
    FreeSpaceComparison
    """
    check_same_grid(evaluated, reference)
    if voxel_size is None:
        for obj in (evaluated, reference):
            if hasattr(obj, "voxel_size"):
                voxel_size = float(obj.voxel_size)
                break
        else:
            raise ValueError("voxel_size is needed when comparing bare leaves")

    def intervals(obj: Any, prob: float, shift: np.ndarray | None) -> FreeIntervals:
        if isinstance(obj, FreeIntervals):
            return obj
        return free_intervals(_leaves_of(obj), prob_to_log_odds(prob), voxel_size, shift)

    ev, ref = _leaves_of(evaluated), _leaves_of(reference)
    raw = [x for x in (ev, ref) if not isinstance(x, FreeIntervals)]
    shift = common_shift(*raw) if raw else None
    if shift is not None and any(isinstance(x, FreeIntervals) for x in (ev, ref)):
        raise ValueError("cannot mix precomputed intervals with leaves that need a shift")
    a = intervals(ev, evaluated_prob, shift)
    b = intervals(ref, reference_prob, shift)
    both = a.intersection_voxels(b)
    v3 = float(voxel_size) ** 3
    return FreeSpaceComparison(
        correct_free_m3=both * v3,
        incorrect_free_m3=(a.voxels - both) * v3,
        evaluated_free_m3=a.voxels * v3,
        reference_free_m3=b.voxels * v3,
    )


class FreeSpaceTracker:
    """Correct and incorrect free space of a map against a reference, kept up to date.

    Gives exactly the numbers of :func:`compare_free_space` on the two maps as they are
    now, but counts only what changed since the last call (the maps stamp the tiles they
    change; :mod:`pdcmap.mapping.volumes`), so it can be asked after every frame. Tied
    to these two map objects: a map loaded anew needs a new tracker.

    Parameters
    ----------
    evaluated, reference : OccupancyMap
        Maps on the same voxel grid.
    evaluated_prob, reference_prob : float
        Free-space probability thresholds (DESIGN §3.7: 0.04 % and 3 %).
    """

    def __init__(self, evaluated: Any, reference: Any, evaluated_prob: float = FREE_PROB_EVALUATED,
                 reference_prob: float = FREE_PROB_REFERENCE):
        check_same_grid(evaluated, reference)
        self.evaluated = evaluated
        self.reference = reference
        self._evaluated_thr = prob_to_log_odds(evaluated_prob)
        self._reference_thr = prob_to_log_odds(reference_prob)
        self._both = free_overlap(evaluated, self._evaluated_thr, reference, self._reference_thr)

    def comparison(self) -> FreeSpaceComparison:
        """The comparison of the maps as they are now."""
        both, a = self._both.voxels(), self._both.voxels_a()
        # The reference's own count is kept by the map, shared by every tracker of it.
        b = self.reference.volume_voxels(BELOW, self._reference_thr)
        v3 = float(self.evaluated.voxel_size) ** 3
        return FreeSpaceComparison(correct_free_m3=both * v3, incorrect_free_m3=(a - both) * v3,
                                   evaluated_free_m3=a * v3, reference_free_m3=b * v3)


def reference_intervals(reference: Any, reference_prob: float = FREE_PROB_REFERENCE) -> FreeIntervals:
    """The reference map's free intervals, to compare several maps against it."""
    leaves = _leaves_of(reference)
    if common_shift(leaves) is not None:
        raise ValueError("reference leaves have negative coordinates; compare maps directly")
    return free_intervals(leaves, prob_to_log_odds(reference_prob), float(reference.voxel_size))


def free_volume_m3(map_or_leaves: Any, prob: float = FREE_PROB_EVALUATED,
                   voxel_size: float | None = None) -> float:
    """Free volume (m^3) of a map's leaves at probability threshold ``prob``."""
    leaves = _leaves_of(map_or_leaves)
    if voxel_size is None:
        voxel_size = float(map_or_leaves.voxel_size)
    o = np.asarray(leaves.log_odds, dtype=np.float64)
    free = np.asarray(leaves.observed, dtype=bool) & (o < prob_to_log_odds(prob))
    size = np.asarray(leaves.size, dtype=np.int64)[free]
    return float((size.astype(np.float64) ** 3).sum() * float(voxel_size) ** 3)


@dataclass
class FreeSpaceBreakdown:
    """Where an evaluated map's free space lies in a reference map (m^3).

    The four parts add up to ``evaluated_free_m3``: free in the reference
    (``correct_free_m3``), observed but occupied there (``o > 0``,
    ``free_in_occupied_m3``), observed and neither (free but not below the reference
    threshold, ``free_in_uncertain_m3``), and never observed by the reference
    (``free_in_unknown_m3``). The protocol's incorrect free space (DESIGN §3.7) is the
    sum of the last three.
    """

    correct_free_m3: float
    free_in_occupied_m3: float
    free_in_uncertain_m3: float
    free_in_unknown_m3: float
    evaluated_free_m3: float
    reference_free_m3: float
    reference_observed_m3: float


def free_space_breakdown(evaluated: Any, reference: Any, *,
                         evaluated_prob: float = FREE_PROB_EVALUATED,
                         reference_prob: float = FREE_PROB_REFERENCE) -> FreeSpaceBreakdown:
    """Split ``evaluated``'s free space by what the reference map says there.

    Parameters
    ----------
    evaluated, reference : OccupancyMap
        Maps on the same voxel grid.
    evaluated_prob, reference_prob : float
        Free-space probability thresholds (DESIGN §3.7).

    Returns
    -------
    FreeSpaceBreakdown
    """
    check_same_grid(evaluated, reference)
    voxel_size = float(evaluated.voxel_size)
    ev, ref = _leaves_of(evaluated), _leaves_of(reference)
    shift = common_shift(ev, ref)
    free = free_intervals(ev, prob_to_log_odds(evaluated_prob), voxel_size, shift)
    # The reference's free, not-occupied (o <= 0) and observed leaves, as the leaves
    # below three thresholds.
    ref_free = free_intervals(ref, prob_to_log_odds(reference_prob), voxel_size, shift)
    ref_not_occupied = free_intervals(ref, float(np.nextafter(0.0, 1.0)), voxel_size, shift)
    ref_observed = free_intervals(ref, float("inf"), voxel_size, shift)
    correct = free.intersection_voxels(ref_free)
    not_occupied = free.intersection_voxels(ref_not_occupied)
    observed = free.intersection_voxels(ref_observed)
    v3 = voxel_size ** 3
    return FreeSpaceBreakdown(
        correct_free_m3=correct * v3,
        free_in_occupied_m3=(observed - not_occupied) * v3,
        free_in_uncertain_m3=(not_occupied - correct) * v3,
        free_in_unknown_m3=(free.voxels - observed) * v3,
        evaluated_free_m3=free.voxels * v3,
        reference_free_m3=ref_free.voxels * v3,
        reference_observed_m3=ref_observed.voxels * v3,
    )
