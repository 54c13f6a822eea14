"""Depth-completion metrics: accuracy, structure, uncertainty ranking and calibration.

Conventions (DESIGN.md §2.4), stated once so that every report can repeat them:

- Metrics are computed on pixels with valid ground truth (finite and > 0), optionally
  restricted to a region (e.g. the hole pixels: raw depth invalid, ground truth valid).
- The signed error is ``pred - gt`` in metres. A pixel the method left without a
  prediction (0 or NaN) counts as predicted depth 0 (its error is ``-gt``, it fails
  every delta threshold) and as infinitely uncertain; ``coverage`` reports the share of
  evaluated pixels that did get a prediction.
- Pooling: over a test set every pixel weighs the same (pixels of all frames are pooled
  before RMSE, MAE, delta, SSIM, calibration and sparsification are computed).
- delta_t = share of pixels with ``max(p / g, g / p) < t``.
- SSIM: 11x11 Gaussian window with sigma 1.5 on depth in metres (data range L = 1 m, so
  C1 = 1e-4 m^2 and C2 = 9e-4 m^2), the SSIM map averaged over the evaluated pixels;
  pixels without ground truth take the predicted value in the ground-truth image so they
  do not look like structure.
- Sparsification: remove the fraction f = 0, 0.01, ..., 0.99 of pixels with the largest
  predicted sigma, compute RMSE (or MAE) of the rest, normalise by its value at f = 0;
  the oracle removes pixels by their true absolute error; AUSE is the trapezoidal
  integral over f of (curve - oracle). Pixels with equal sigma are removed as a group
  in expectation (the curve interpolates linearly inside a tie), so a constant sigma
  gives the same AUSE as a random order would on average.
- Calibration: share of pixels with ``|error| <= k sigma`` for k = 1, 2, 3 (a Gaussian
  error with the true sigma gives 68.3 / 95.4 / 99.7 %); a pixel without prediction has
  infinite sigma and so counts as covered (check ``coverage``).
- Overshoot (what matters for mapping: a completed depth beyond the true surface carves
  free space through it): share of pixels with ``p > (1 + 0.05) g``; with sigma also
  the share whose one-sigma lower bound still overshoots, ``p - sigma > (1 + 0.05) g``;
  with the camera's focal lengths the volume between the true and the predicted surface
  over the overshooting pixels, ``sum (p^3 - g^3) / (3 fx fy)`` (m^3 per frame: the free
  space one view would carve wrongly).

Pure functions take NumPy arrays (``(H, W)`` images or flat ``(N,)`` pixel arrays);
:class:`CompletionMetrics` pools them over the frames of a test set.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import kornia
import numpy as np
import torch
from scipy.special import erfinv

DELTA_THRESHOLDS: tuple[float, ...] = (1.05, 1.10, 1.25, 1.25**2, 1.25**3)
DELTA_NAMES: tuple[str, ...] = ("delta_1.05", "delta_1.10", "delta_1.25", "delta_1.25^2", "delta_1.25^3")
SPARSIFICATION_FRACTIONS: np.ndarray = np.arange(100) / 100.0
CALIBRATION_KS: tuple[float, ...] = (1.0, 2.0, 3.0)
GAUSSIAN_CALIBRATION: tuple[float, ...] = (0.6827, 0.9545, 0.9973)
#: Relative depth beyond the truth from which a pixel counts as overshooting.
OVERSHOOT_TOLERANCE = 0.05
SSIM_WINDOW = 11
SSIM_MAX_VAL = 1.0  # metres: the data range L of SSIM's stabilising constants

_trapezoid = getattr(np, "trapezoid", None) or np.trapz  # NumPy < 2 has only trapz


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Boolean mask of pixels holding a depth value (finite and > 0)."""
    depth = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0)


def evaluation_mask(gt: np.ndarray, region: np.ndarray | None = None) -> np.ndarray:
    """Pixels to evaluate: valid ground truth, intersected with ``region`` if given."""
    mask = valid_depth(gt)
    if region is not None:
        region = np.asarray(region, dtype=bool)
        if region.shape != mask.shape:
            raise ValueError(f"region mask shape {region.shape} differs from depth shape {mask.shape}")
        mask &= region
    return mask


def _check_same_shape(**arrays: np.ndarray) -> None:
    shapes = {name: np.shape(a) for name, a in arrays.items() if a is not None}
    if len(set(shapes.values())) > 1:
        raise ValueError(f"arrays must have the same shape, got {shapes}")


def _pixels(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Prediction (missing -> 0) and ground truth (float64) at the evaluated pixels."""
    pred = np.asarray(pred)
    gt = np.asarray(gt)
    _check_same_shape(pred=pred, gt=gt, mask=mask)
    m = evaluation_mask(gt, mask)
    p = np.where(valid_depth(pred), pred, 0.0)[m].astype(np.float64)
    return p, gt[m].astype(np.float64)


def rmse(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root-mean-square depth error in metres over valid-ground-truth pixels (NaN if none).

    Parameters
    ----------
    pred, gt : ndarray, same shape
        Predicted and true depth in metres; 0 or NaN = no value.
    mask : ndarray of bool, optional
        Restrict the evaluation to these pixels (still requires valid ``gt``).
    """
    p, g = _pixels(pred, gt, mask)
    return float(np.sqrt(np.mean((p - g) ** 2))) if g.size else float("nan")


def mae(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean absolute depth error in metres over valid-ground-truth pixels (NaN if none)."""
    p, g = _pixels(pred, gt, mask)
    return float(np.mean(np.abs(p - g))) if g.size else float("nan")


def delta_ratio(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``max(p / g, g / p)`` per pixel (inf where the prediction is missing or 0)."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.maximum(pred / gt, gt / pred)
    return np.where(valid_depth(pred) & valid_depth(gt), ratio, np.inf)


def delta_accuracy(
    pred: np.ndarray,
    gt: np.ndarray,
    mask: np.ndarray | None = None,
    thresholds: tuple[float, ...] = DELTA_THRESHOLDS,
) -> np.ndarray:
    """Share of pixels with ``max(p / g, g / p) < t`` for each threshold ``t``.

    Returns
    -------
    ndarray, (len(thresholds),) float64
        Shares in [0, 1] (NaN if no pixel is evaluated).
    """
    p, g = _pixels(pred, gt, mask)
    if not g.size:
        return np.full(len(thresholds), np.nan)
    ratio = delta_ratio(p, g)
    return np.array([np.mean(ratio < t) for t in thresholds])


def ssim_map(
    pred: np.ndarray,
    gt: np.ndarray,
    window_size: int = SSIM_WINDOW,
    max_val: float = SSIM_MAX_VAL,
) -> np.ndarray:
    """Per-pixel SSIM between predicted and true depth in metres (kornia).

    Pixels without ground truth take the predicted value in the ground-truth image, and
    missing predictions count as 0, so that only real differences lower the map.

    The local moments are computed in float64: a variance ``E[x^2] - E[x]^2`` of depths of
    a few metres loses about 1e-6 m^2 in float32, which against ``C2 = 9e-4 m^2`` moves
    SSIM by up to 2e-3 on smooth surfaces.

    Returns
    -------
    ndarray, (H, W) float32
    """
    pred = np.asarray(pred, dtype=np.float32)
    gt = np.asarray(gt, dtype=np.float32)
    _check_same_shape(pred=pred, gt=gt)
    if pred.ndim != 2:
        raise ValueError(f"ssim_map expects (H, W) depth images, got shape {pred.shape}")
    p = np.where(valid_depth(pred), pred, 0.0).astype(np.float64)
    g = np.where(valid_depth(gt), gt, p).astype(np.float64)
    with torch.no_grad():
        tp = torch.from_numpy(p)[None, None]
        tg = torch.from_numpy(g)[None, None]
        out = kornia.metrics.ssim(tp, tg, window_size, max_val=max_val, padding="same")
    return out[0, 0].numpy().astype(np.float32)


def ssim(
    pred: np.ndarray,
    gt: np.ndarray,
    mask: np.ndarray | None = None,
    window_size: int = SSIM_WINDOW,
    max_val: float = SSIM_MAX_VAL,
) -> float:
    """Mean SSIM over the valid-ground-truth pixels (optionally within ``mask``)."""
    m = evaluation_mask(gt, mask)
    if not m.any():
        return float("nan")
    return float(np.mean(ssim_map(pred, gt, window_size, max_val)[m], dtype=np.float64))


def overshoot_volume(pred: np.ndarray, gt: np.ndarray, fx: float, fy: float,
                     tolerance: float = OVERSHOOT_TOLERANCE) -> float:
    """Volume (m^3) between the true and the predicted surface where a prediction lies
    beyond the truth by more than ``tolerance`` (relative).

    Each pixel is a frustum of solid angle 1 / (fx fy) per unit depth squared, so the
    space between depths g < p is (p^3 - g^3) / (3 fx fy): the free space one view of the
    prediction would carve wrongly.

    Parameters
    ----------
    pred, gt : ndarray, (H, W) or (N,)
        Predicted and true depth (m); pixels without a valid value in either are ignored.
    fx, fy : float
        Focal lengths (pixels).
    tolerance : float
        Relative overshoot below which a pixel is not counted.
    """
    p, g = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    _check_same_shape(pred=p, gt=g)
    with np.errstate(invalid="ignore"):
        over = valid_depth(p) & valid_depth(g) & (p > (1.0 + tolerance) * g)
    return float(np.sum(p[over] ** 3 - g[over] ** 3) / (3.0 * fx * fy))


def calibration(
    errors: np.ndarray, sigma: np.ndarray, ks: tuple[float, ...] = CALIBRATION_KS
) -> np.ndarray:
    """Share of pixels whose absolute error is at most ``k`` predicted sigmas.

    Parameters
    ----------
    errors, sigma : ndarray, (N,)
        Signed errors and predicted standard deviations in metres (NaN sigma = never).

    Returns
    -------
    ndarray, (len(ks),) float64
    """
    errors = np.abs(np.asarray(errors, dtype=np.float64))
    sigma = np.asarray(sigma, dtype=np.float64)
    _check_same_shape(errors=errors, sigma=sigma)
    if not errors.size:
        return np.full(len(ks), np.nan)
    with np.errstate(invalid="ignore"):
        return np.array([np.mean(errors <= k * sigma) for k in ks])


def _fraction_keep_counts(n: int, fractions: np.ndarray) -> np.ndarray:
    """How many pixels remain after removing each fraction (at least one)."""
    removed = np.floor(np.asarray(fractions, dtype=np.float64) * n + 0.5).astype(np.int64)
    return np.clip(n - removed, 1, n)


def sparsification_curve(
    errors: np.ndarray,
    key: np.ndarray,
    fractions: np.ndarray = SPARSIFICATION_FRACTIONS,
    statistic: str = "rmse",
) -> np.ndarray:
    """Normalised error of the pixels left after removing those with the largest ``key``.

    Parameters
    ----------
    errors : ndarray, (N,)
        Signed errors in metres.
    key : ndarray, (N,)
        Removal order: the fraction ``f`` of pixels with the largest key goes first
        (predicted sigma for the method, ``|error|`` for the oracle). NaN counts as +inf.
        Pixels with equal keys are removed together in expectation: inside a tie the
        retained error sum is interpolated linearly, i.e. the curve is the expectation
        over random tie-breaking (for RMSE, of the mean squared error).
    fractions : ndarray, (F,)
        Removed fractions in [0, 1).
    statistic : {'rmse', 'mae'}

    Returns
    -------
    ndarray, (F,) float64
        The statistic of the retained pixels divided by its value over all pixels
        (zeros when every error is 0; NaN when there are no pixels).
    """
    errors = np.asarray(errors, dtype=np.float64).ravel()
    key = np.asarray(key, dtype=np.float64).ravel()
    _check_same_shape(errors=errors, key=key)
    fractions = np.asarray(fractions, dtype=np.float64)
    n = errors.size
    if n == 0:
        return np.full(fractions.shape, np.nan)
    if statistic == "rmse":
        values = errors**2
    elif statistic == "mae":
        values = np.abs(errors)
    else:
        raise ValueError(f"statistic must be 'rmse' or 'mae', got {statistic!r}")
    key = np.where(np.isnan(key), np.inf, key)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    cumulative = np.concatenate([[0.0], np.cumsum(values[order])])
    # Tie groups [start_g, end_g) of equal keys in ascending order.
    starts = np.flatnonzero(np.concatenate([[True], sorted_key[1:] != sorted_key[:-1]]))
    ends = np.append(starts[1:], n)
    keep = _fraction_keep_counts(n, fractions)
    g = np.searchsorted(starts, keep, side="right") - 1
    s, e = starts[g], ends[g]
    group_mean = (cumulative[e] - cumulative[s]) / (e - s)
    kept_sum = cumulative[s] + (keep - s) * group_mean
    stat = kept_sum / keep
    total = cumulative[-1] / n
    if statistic == "rmse":
        stat, total = np.sqrt(np.maximum(stat, 0.0)), np.sqrt(total)
    if total <= 0:
        return np.zeros(fractions.shape)
    return stat / total


def ause(curve: np.ndarray, oracle: np.ndarray, fractions: np.ndarray = SPARSIFICATION_FRACTIONS) -> float:
    """Area between a sparsification curve and the oracle's (trapezoid over ``fractions``)."""
    diff = np.asarray(curve, dtype=np.float64) - np.asarray(oracle, dtype=np.float64)
    return float(_trapezoid(diff, np.asarray(fractions, dtype=np.float64)))


@dataclass
class Sparsification:
    """Sparsification curves and AUSE values of one pooled set of pixels.

    Attributes
    ----------
    fractions : ndarray, (F,)
    rmse_method, rmse_oracle, rmse_random, mae_method, mae_oracle, mae_random : ndarray, (F,)
        Normalised curves (ordering by predicted sigma, by true error, at random).
    ause_rmse, ause_mae : float
        AUSE of the method's ordering.
    ause_rmse_random, ause_mae_random : float
        AUSE of the (seeded) random ordering: the "no information" reference.
    """

    fractions: np.ndarray
    rmse_method: np.ndarray
    rmse_oracle: np.ndarray
    rmse_random: np.ndarray
    mae_method: np.ndarray
    mae_oracle: np.ndarray
    mae_random: np.ndarray
    ause_rmse: float
    ause_mae: float
    ause_rmse_random: float
    ause_mae_random: float

    def curves(self) -> dict[str, list[float]]:
        """The curves as plain lists (for JSON)."""
        names = ("fractions", "rmse_method", "rmse_oracle", "rmse_random", "mae_method", "mae_oracle", "mae_random")
        return {name: [float(v) for v in getattr(self, name)] for name in names}


def sparsification(
    errors: np.ndarray,
    sigma: np.ndarray,
    fractions: np.ndarray = SPARSIFICATION_FRACTIONS,
    seed: int = 0,
) -> Sparsification:
    """Sparsification curves (method, oracle, random) and AUSE for RMSE and MAE.

    Parameters
    ----------
    errors, sigma : ndarray, (N,)
        Pooled signed errors and predicted sigmas in metres.
    fractions : ndarray, (F,)
        Removed fractions (default 0, 0.01, ..., 0.99).
    seed : int
        Seed of the random ordering.
    """
    errors = np.asarray(errors, dtype=np.float64).ravel()
    sigma = np.asarray(sigma, dtype=np.float64).ravel()
    fractions = np.asarray(fractions, dtype=np.float64)
    random_key = np.random.default_rng(seed).permutation(errors.size).astype(np.float64)
    abs_err = np.abs(errors)
    curves = {}
    for stat in ("rmse", "mae"):
        curves[f"{stat}_method"] = sparsification_curve(errors, sigma, fractions, stat)
        curves[f"{stat}_oracle"] = sparsification_curve(errors, abs_err, fractions, stat)
        curves[f"{stat}_random"] = sparsification_curve(errors, random_key, fractions, stat)
    return Sparsification(
        fractions=fractions,
        **curves,
        ause_rmse=ause(curves["rmse_method"], curves["rmse_oracle"], fractions),
        ause_mae=ause(curves["mae_method"], curves["mae_oracle"], fractions),
        ause_rmse_random=ause(curves["rmse_random"], curves["rmse_oracle"], fractions),
        ause_mae_random=ause(curves["mae_random"], curves["mae_oracle"], fractions),
    )


class CompletionMetrics:
    """Pools completion metrics over the frames of a test set (one method, one region).

    Sums for RMSE, MAE, delta, SSIM, coverage and calibration are exact (float64). For
    sparsification the per-pixel errors and sigmas are kept as float32; with
    ``max_pixels`` set, a uniform random subsample of at most that many pixels is kept
    instead (each stored pixel survives with the same probability, halved whenever the
    store overflows), which keeps memory bounded on long test sets.

    Parameters
    ----------
    fractions : ndarray, (F,)
        Sparsification fractions.
    seed : int
        Seed of the random ordering and of the subsampling.
    max_pixels : int, optional
        Bound on the pixels kept for sparsification (None = keep all).
    window_size, max_val : int, float
        SSIM window and data range (metres).

    Examples
    --------
    >>> acc = CompletionMetrics()
    >>> for pred, sigma, gt in frames:          # doctest: +SKIP
    ...     acc.update(pred, gt, sigma)
    >>> acc.result()["rmse"]                    # doctest: +SKIP
    """

    def __init__(
        self,
        fractions: np.ndarray = SPARSIFICATION_FRACTIONS,
        seed: int = 0,
        max_pixels: int | None = None,
        window_size: int = SSIM_WINDOW,
        max_val: float = SSIM_MAX_VAL,
    ):
        if max_pixels is not None and max_pixels < 1:
            raise ValueError(f"max_pixels must be positive, got {max_pixels}")
        self.fractions = np.asarray(fractions, dtype=np.float64)
        self.seed = int(seed)
        self.max_pixels = max_pixels
        self.window_size = window_size
        self.max_val = max_val
        self._rng = np.random.default_rng(self.seed + 1)
        self._keep_prob = 1.0
        self.n_frames = 0
        self.n_pixels = 0
        self._n_predicted = 0
        self._sum_sq = 0.0
        self._sum_abs = 0.0
        self._delta = np.zeros(len(DELTA_THRESHOLDS))
        self._ssim_sum = 0.0
        self._has_sigma: bool | None = None
        self._sigma_sum = 0.0
        self._sigma_count = 0
        self._calib = np.zeros(len(CALIBRATION_KS))
        self._over = 0
        self._over_lower = 0
        self._over_m3 = 0.0
        self._has_focal: bool | None = None
        self._errors: list[np.ndarray] = []
        self._sigmas: list[np.ndarray] = []
        self._stored = 0
        self._cached: Sparsification | None = None

    def update(
        self,
        pred: np.ndarray,
        gt: np.ndarray,
        sigma: np.ndarray | None = None,
        region: np.ndarray | None = None,
        ssim_values: np.ndarray | None = None,
        focal: tuple[float, float] | None = None,
    ) -> int:
        """Add one frame.

        Parameters
        ----------
        pred, gt : ndarray, (H, W)
            Predicted and true depth in metres (0 or NaN = none).
        sigma : ndarray, (H, W), optional
            Predicted standard deviation in metres. Either every frame has one or none.
        region : ndarray of bool, (H, W), optional
            Evaluate only these pixels (still requires valid ``gt``).
        ssim_values : ndarray, (H, W), optional
            A precomputed :func:`ssim_map` of ``pred`` and ``gt`` (saves recomputing it
            when the same frame is added to several regions).
        focal : (fx, fy), optional
            The frame's focal lengths (pixels), for the overshoot volume. Either every
            frame has them or none does.

        Returns
        -------
        int
            Number of pixels added.
        """
        pred = np.asarray(pred)
        gt = np.asarray(gt)
        _check_same_shape(pred=pred, gt=gt, sigma=sigma, region=region)
        if (sigma is not None) != bool(self._has_sigma) and self._has_sigma is not None:
            raise ValueError("either every frame comes with sigma or none does")
        self._has_sigma = sigma is not None
        if (focal is not None) != bool(self._has_focal) and self._has_focal is not None:
            raise ValueError("either every frame comes with focal lengths or none does")
        self._has_focal = focal is not None
        self.n_frames += 1
        m = evaluation_mask(gt, region)
        n = int(m.sum())
        if n == 0:
            return 0
        predicted = valid_depth(pred)[m]
        p = np.where(predicted, pred[m], 0.0).astype(np.float64)
        g = gt[m].astype(np.float64)
        err = p - g
        self.n_pixels += n
        self._n_predicted += int(predicted.sum())
        self._sum_sq += float(np.sum(err**2))
        self._sum_abs += float(np.sum(np.abs(err)))
        over = p > (1.0 + OVERSHOOT_TOLERANCE) * g
        self._over += int(np.count_nonzero(over))
        if focal is not None:
            self._over_m3 += overshoot_volume(p, g, focal[0], focal[1])
        ratio = delta_ratio(p, g)
        self._delta += [np.count_nonzero(ratio < t) for t in DELTA_THRESHOLDS]
        if ssim_values is None:
            ssim_values = ssim_map(pred, gt, self.window_size, self.max_val)
        self._ssim_sum += float(np.sum(ssim_values[m], dtype=np.float64))
        if sigma is not None:
            s = np.asarray(sigma, dtype=np.float64)[m]
            s = np.where(predicted & np.isfinite(s), s, np.inf)
            finite = np.isfinite(s)
            self._sigma_sum += float(s[finite].sum())
            self._sigma_count += int(finite.sum())
            with np.errstate(invalid="ignore"):
                self._calib += [np.count_nonzero(np.abs(err) <= k * s) for k in CALIBRATION_KS]
                self._over_lower += int(np.count_nonzero(p - s > (1.0 + OVERSHOOT_TOLERANCE) * g))
            self._store(err.astype(np.float32), s.astype(np.float32))
        return n

    def _store(self, err: np.ndarray, sig: np.ndarray) -> None:
        if self._keep_prob < 1.0:
            keep = self._rng.random(err.size) < self._keep_prob
            err, sig = err[keep], sig[keep]
        self._cached = None
        self._errors.append(err)
        self._sigmas.append(sig)
        self._stored += err.size
        while self.max_pixels is not None and self._stored > self.max_pixels:
            # Halve the survival probability of every pixel, stored or to come.
            self._keep_prob *= 0.5
            errors, sigmas = self._pooled()
            keep = self._rng.random(errors.size) < 0.5
            self._errors, self._sigmas = [errors[keep]], [sigmas[keep]]
            self._stored = int(keep.sum())

    def _pooled(self) -> tuple[np.ndarray, np.ndarray]:
        if not self._errors:
            return np.zeros(0, np.float32), np.zeros(0, np.float32)
        return np.concatenate(self._errors), np.concatenate(self._sigmas)

    @property
    def pooled_errors(self) -> np.ndarray:
        """(N,) float32 signed errors kept for sparsification."""
        return self._pooled()[0]

    @property
    def pooled_sigma(self) -> np.ndarray:
        """(N,) float32 sigmas kept for sparsification (inf where no prediction)."""
        return self._pooled()[1]

    def sparsification(self) -> Sparsification | None:
        """Curves and AUSE over the pooled pixels (None without sigma or pixels; cached)."""
        if self._cached is None:
            errors, sigmas = self._pooled()
            if not self._has_sigma or errors.size == 0:
                return None
            self._cached = sparsification(errors, sigmas, self.fractions, self.seed)
        return self._cached

    def result(self) -> dict[str, float | int]:
        """The pooled metrics as a flat dictionary (NaN where undefined).

        Keys: ``n_frames``, ``n_pixels``, ``coverage``, ``rmse``, ``mae``, the
        :data:`DELTA_NAMES`, ``ssim``, ``overshoot`` (share), ``overshoot_m3_per_frame``
        (NaN without focal lengths); with sigma also ``mean_sigma``, ``ause_rmse``,
        ``ause_mae``, ``ause_rmse_random``, ``ause_mae_random``, ``calib_1sigma``,
        ``calib_2sigma``, ``calib_3sigma``, ``overshoot_1sigma`` (share whose
        ``p - sigma`` still overshoots).
        """
        n = self.n_pixels
        nan = float("nan")
        out: dict[str, float | int] = {"n_frames": self.n_frames, "n_pixels": n}
        out["coverage"] = self._n_predicted / n if n else nan
        out["rmse"] = float(np.sqrt(self._sum_sq / n)) if n else nan
        out["mae"] = self._sum_abs / n if n else nan
        for name, count in zip(DELTA_NAMES, self._delta):
            out[name] = float(count / n) if n else nan
        out["ssim"] = self._ssim_sum / n if n else nan
        out["overshoot"] = self._over / n if n else nan
        out["overshoot_m3_per_frame"] = (self._over_m3 / self.n_frames if self._has_focal and self.n_frames
                                         else nan)
        if self._has_sigma:
            out["mean_sigma"] = self._sigma_sum / self._sigma_count if self._sigma_count else nan
            sp = self.sparsification()
            out["ause_rmse"] = sp.ause_rmse if sp else nan
            out["ause_mae"] = sp.ause_mae if sp else nan
            out["ause_rmse_random"] = sp.ause_rmse_random if sp else nan
            out["ause_mae_random"] = sp.ause_mae_random if sp else nan
            for k, count in zip(CALIBRATION_KS, self._calib):
                out[f"calib_{k:g}sigma"] = float(count / n) if n else nan
            out["overshoot_1sigma"] = self._over_lower / n if n else nan
        return out


#: Nominal coverages of :func:`reliability_curve`.
RELIABILITY_LEVELS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.683, 0.7, 0.8, 0.9, 0.954, 0.99)


def reliability_curve(errors: np.ndarray, sigma: np.ndarray,
                      levels: tuple[float, ...] = RELIABILITY_LEVELS) -> np.ndarray:
    """Observed coverage of Gaussian intervals of each nominal coverage (a reliability curve).

    For a nominal coverage ``p`` the interval is ``|error| <= k sigma`` with
    ``k = sqrt(2) erfinv(p)`` (``p = 0.683`` gives k = 1); a calibrated sigma gives an
    observed share ``p`` at every level, one too small a curve below the diagonal.

    Parameters
    ----------
    errors, sigma : ndarray, (N,)
        Signed errors and predicted standard deviations (m), as :func:`calibration`.
    levels : tuple of float
        Nominal coverages in (0, 1).

    Returns
    -------
    ndarray, (len(levels),) float64
        Observed shares (NaN without pixels).
    """
    levels_arr = np.asarray(levels, dtype=np.float64)
    if np.any((levels_arr <= 0) | (levels_arr >= 1)):
        raise ValueError(f"nominal coverages must lie in (0, 1), got {levels}")
    ks = np.sqrt(2.0) * erfinv(levels_arr)
    return calibration(errors, sigma, tuple(float(k) for k in ks))


def error_histogram(errors: np.ndarray, limit_m: float = 2.0, bins: int = 80) -> dict[str, Any]:
    """Histogram of signed errors (m) on ``[-limit_m, limit_m]`` as shares of all pixels.

    Returns
    -------
    dict
        ``edges_m`` (bins + 1), ``share`` (per bin), ``below`` and ``above`` (shares
        outside the range), ``n`` (pixels counted).
    """
    errors = np.asarray(errors, dtype=np.float64).ravel()
    edges = np.linspace(-float(limit_m), float(limit_m), int(bins) + 1)
    n = errors.size
    counts, _ = np.histogram(errors, bins=edges)
    share = counts / n if n else np.zeros(int(bins))
    return {"edges_m": [round(float(e), 9) for e in edges], "share": share.tolist(),
            "below": float(np.mean(errors < -limit_m)) if n else 0.0,
            "above": float(np.mean(errors > limit_m)) if n else 0.0, "n": int(n)}


#: Angular thresholds (degrees) of the surface-normal literature's "within t" shares.
NORMAL_THRESHOLDS_DEG: tuple[float, ...] = (11.25, 22.5, 30.0)


def normal_angle_deg(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Angle (degrees) between predicted and true surface normals, per pixel.

    Parameters
    ----------
    pred, gt : ndarray, (..., 3)
        Normals (need not be unit length); a zero vector has no direction.

    Returns
    -------
    ndarray, (...) float64
        In [0, 180]; NaN where either normal is zero or not finite.
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape or pred.shape[-1:] != (3,):
        raise ValueError(f"normals must be (..., 3) arrays of one shape, got {pred.shape} and {gt.shape}")
    norm = np.linalg.norm(pred, axis=-1) * np.linalg.norm(gt, axis=-1)
    ok = np.isfinite(norm) & (norm > 0)
    cos = np.einsum("...i,...i->...", np.nan_to_num(pred), np.nan_to_num(gt)) / np.where(ok, norm, 1.0)
    return np.where(ok, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), np.nan)


def normal_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None,
                   thresholds_deg: tuple[float, ...] = NORMAL_THRESHOLDS_DEG) -> dict[str, float]:
    """Angular error statistics of predicted normals over the pixels of ``mask``.

    Pixels where either normal is undefined (zero) are left out; ``coverage`` is the
    share of ``mask`` pixels with a true normal that the prediction covers.

    Returns
    -------
    dict
        ``mean_deg``, ``median_deg``, ``within_T`` (share with error < T degrees, for
        each threshold, e.g. ``within_11.25``), ``pixels`` (counted), ``coverage``.
    """
    angle = normal_angle_deg(pred, gt)
    has_gt = np.linalg.norm(np.nan_to_num(np.asarray(gt, np.float64)), axis=-1) > 0
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != angle.shape:
            raise ValueError(f"mask has shape {mask.shape}, the normals {angle.shape}")
        has_gt &= mask
    values = angle[has_gt & np.isfinite(angle)]
    out: dict[str, float] = {"pixels": int(values.size),
                             "coverage": float(values.size / has_gt.sum()) if has_gt.any() else float("nan")}
    if values.size == 0:
        out.update({"mean_deg": float("nan"), "median_deg": float("nan")})
        out.update({f"within_{t:g}": float("nan") for t in thresholds_deg})
        return out
    out.update({"mean_deg": float(values.mean()), "median_deg": float(np.median(values))})
    out.update({f"within_{t:g}": float(np.mean(values < t)) for t in thresholds_deg})
    return out
