"""The per-pixel measurement model and the inverse sensor model (DESIGN.md §3.1-3.3).

Pure NumPy functions (vectorised, used by the reference integrator, the fusion
strategies and tests) and their numba-compiled scalar twins (``*_nb``) used inside the
integration kernels. Both follow the same formulas:

- sigma(z) = clamp(k_sigma z^2, sigma_min, sigma_max) (quadratic) or k_sigma z (linear);
- tau(z) = clamp(k_tau z, tau_min, tau_max);
- l(d) = l_min for d < -3 sigma; clamp(l_max d / (3 sigma), l_min, l_max) for
  -3 sigma <= d < tau/2; the value at tau/2 for tau/2 <= d < tau; no update for d >= tau;
- fusion: w <- min(w + 1, w_max); L <- (L (w - 1) + l) / w; o = L w.

The map stores o and w per cell rather than L and w: with o = L w the fusion rule reads
o <- o (w' - 1) / w + l, i.e. o + l below the cap and o (w_max - 1) / w_max + l at it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pdcmap._numba import njit
from pdcmap.mapping.config import SensorConfig


def sigma_quadratic(z, k_sigma: float, sigma_min: float, sigma_max: float) -> np.ndarray:
    """Quadratic depth uncertainty clamp(k_sigma z^2, sigma_min, sigma_max) in metres."""
    z = np.asarray(z, dtype=np.float64)
    return np.clip(k_sigma * z * z, sigma_min, sigma_max)


def sigma_linear(z, k_sigma: float, sigma_min: float, sigma_max: float) -> np.ndarray:
    """Linear depth uncertainty clamp(k_sigma z, sigma_min, sigma_max) in metres."""
    z = np.asarray(z, dtype=np.float64)
    return np.clip(k_sigma * z, sigma_min, sigma_max)


def sigma_from_depth(z, sensor: SensorConfig) -> np.ndarray:
    """sigma(z) (m) of ``sensor``'s model for depths ``z`` (m), any shape, float64."""
    fn = sigma_quadratic if sensor.sigma_model == "quadratic" else sigma_linear
    return fn(z, sensor.k_sigma, sensor.sigma_min, sensor.sigma_max)


def tau(z, sensor: SensorConfig) -> np.ndarray:
    """Surface thickness tau(z) = clamp(k_tau z, tau_min, tau_max) in metres."""
    z = np.asarray(z, dtype=np.float64)
    return np.clip(sensor.k_tau * z, sensor.tau_min, sensor.tau_max)


def signed_distance(z_point, range_point, z_measured) -> np.ndarray:
    """Distance along the ray from the measured surface, positive behind it (m).

    d = (z_point - z_measured) * range_point / z_point.
    """
    z_point = np.asarray(z_point, dtype=np.float64)
    return (z_point - z_measured) * np.asarray(range_point, dtype=np.float64) / z_point


def inverse_sensor_model(d, sigma, tau_, log_odds_min: float = -5.015,
                         log_odds_max: float = 5.015) -> np.ndarray:
    """Log-odds update l of one observation of points at signed distance ``d``.

    Parameters
    ----------
    d : array_like
        Signed distance along the ray (m), positive behind the measured surface.
    sigma, tau_ : array_like
        Depth uncertainty and surface thickness (m), broadcast against ``d``.
    log_odds_min, log_odds_max : float
        The clamps l_min < 0 < l_max.

    Returns
    -------
    ndarray, float64
        l for each point; NaN where there is no update (d >= tau).
    """
    d = np.asarray(d, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64)
    tau_ = np.asarray(tau_, dtype=np.float64)
    dd = np.minimum(d, 0.5 * tau_)
    l = np.clip(log_odds_max * dd / (3.0 * sigma), log_odds_min, log_odds_max)
    l = np.where(d < -3.0 * sigma, log_odds_min, l)
    return np.where(d >= tau_, np.nan, l)


def fuse(L, w, l, weight_max: int = 20):
    """Mean + weight fusion of one update ``l`` into cells with mean L and count w.

    Returns
    -------
    (L_new, w_new) : ndarrays
        w_new = min(w + 1, weight_max), L_new = (L (w_new - 1) + l) / w_new.
    """
    w_new = np.minimum(np.asarray(w) + 1, weight_max)
    L_new = (np.asarray(L, dtype=np.float64) * (w_new - 1) + l) / w_new
    return L_new, w_new


#: Relative margin of :func:`sensor_free_threshold`: float32 sums of equal updates land
#: on either side of their exact value.
SENSOR_FREE_MARGIN = 1e-3


def sensor_free_threshold(free_only_count, log_odds_min: float, margin: float = SENSOR_FREE_MARGIN):
    """Log-odds below which a cell holds free evidence from sensor pixels.

    A cell that took ``free_only_count`` = c updates from free-space-only pixels
    (``SensorConfig.free_only_cap``) got at least l_min = ``log_odds_min`` from each;
    occupied sensor updates only raise o, and the fusion's moving average and clamps only
    pull it towards 0. So o >= c l_min unless sensor pixels gave the cell free evidence,
    and o < (1 + margin) c l_min + margin l_min means they did.

    Parameters
    ----------
    free_only_count : int or array of int
    log_odds_min : float
        l_min (< 0).
    margin : float
        Relative margin (> 0).

    Returns
    -------
    float or ndarray
    """
    base, per_count = sensor_free_threshold_line(log_odds_min, margin)
    return base + per_count * np.asarray(free_only_count, np.float64)


def sensor_free_threshold_line(log_odds_min: float, margin: float = SENSOR_FREE_MARGIN) -> tuple[float, float]:
    """:func:`sensor_free_threshold` as (base, per_count): threshold = base + per_count c."""
    return margin * log_odds_min, (1.0 + margin) * log_odds_min


def probability_to_log_odds(p: float) -> float:
    """log(p / (1 - p))."""
    return float(np.log(p / (1.0 - p)))


def log_odds_to_probability(o):
    """1 / (1 + exp(-o))."""
    return 1.0 / (1.0 + np.exp(-np.asarray(o, dtype=np.float64)))


# ---------------------------------------------------------------- compiled twins

class SensorParams(NamedTuple):
    """The sensor model and valid depth range as the compiled kernels take them.

    The fields of :class:`~pdcmap.mapping.config.SensorConfig` (``sigma_model`` as its
    id: 0 quadratic, 1 linear), and the map's near and far planes (m).
    """

    sigma_model_id: int
    k_sigma: float
    sigma_min: float
    sigma_max: float
    k_tau: float
    tau_min: float
    tau_max: float
    log_odds_min: float
    log_odds_max: float
    weight_max: int
    near_plane: float
    far_plane: float


def sensor_params(sensor: SensorConfig, near_plane: float, far_plane: float) -> SensorParams:
    """:class:`SensorParams` of ``sensor`` and a valid depth range [near, far] (m)."""
    return SensorParams(sensor.sigma_model_id, float(sensor.k_sigma), float(sensor.sigma_min),
                        float(sensor.sigma_max), float(sensor.k_tau), float(sensor.tau_min),
                        float(sensor.tau_max), float(sensor.log_odds_min), float(sensor.log_odds_max),
                        int(sensor.weight_max), float(near_plane), float(far_plane))


@njit(cache=True, nogil=True, inline="always")
def _clamp(x: float, lo: float, hi: float) -> float:
    """x clamped into [lo, hi] (NaN stays NaN)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True, nogil=True, inline="always")
def sigma_nb(z: float, model: int, k_sigma: float, sigma_min: float, sigma_max: float) -> float:
    """Scalar sigma(z); ``model`` 0 = quadratic, 1 = linear."""
    return _clamp(k_sigma * z * z if model == 0 else k_sigma * z, sigma_min, sigma_max)


@njit(cache=True, nogil=True, inline="always")
def tau_nb(z: float, k_tau: float, tau_min: float, tau_max: float) -> float:
    """Scalar tau(z)."""
    return _clamp(k_tau * z, tau_min, tau_max)


@njit(cache=True, nogil=True, inline="always")
def inverse_sensor_model_nb(d: float, sigma: float, tau_: float, l_min: float, l_max: float) -> float:
    """Scalar l(d); NaN-free: the caller must skip d >= tau itself."""
    if d < -3.0 * sigma:
        return l_min
    dd = d if d < 0.5 * tau_ else 0.5 * tau_
    return _clamp(l_max * dd / (3.0 * sigma), l_min, l_max)


@njit(cache=True, nogil=True, inline="always")
def inverse_sensor_model_inv_nb(d: float, inv3sigma: float, tau_: float, l_min: float, l_max: float) -> float:
    """:func:`inverse_sensor_model_nb` taking 1 / (3 sigma) (saves a division per voxel)."""
    if d * inv3sigma < -1.0:
        return l_min
    dd = d if d < 0.5 * tau_ else 0.5 * tau_
    return _clamp(l_max * dd * inv3sigma, l_min, l_max)


@njit(cache=True, nogil=True, inline="always")
def fuse_o_nb(o: float, w: int, l: float, w_max: int):
    """One fusion step on (o, w) with o = L w; returns (o_new, w_new)."""
    if w <= 0:
        return l, 1
    if w < w_max:
        return o + l, w + 1
    return o * (w_max - 1) / w_max + l, w_max
