"""Post-hoc calibration of the completion network's sigma, and calibrated lower bounds.

The network's sigma is fitted by a Gaussian likelihood on its training crops; on whole
frames it is too wide on some pixels and too narrow on others, and the errors are
heavy-tailed and one-sided. A :class:`Calibration` is fitted after training, on
validation frames with ground truth, from the *signed normalised error* of every pixel

.. math::

    u = \\log(z / z_{true}) \\, z / \\sigma        \\quad (\\text{space} = \\text{"log"}),
    \\qquad u = (z - z_{true}) / \\sigma           \\quad (\\text{space} = \\text{"linear"}),

(``z`` the completed depth, ``sigma`` the predicted one; ``u > 0`` is an overshoot,
the direction that creates false free space). Pixels are split into *regimes* by what
is known at inference time: measured or hole, and for holes bins of the distance to the
nearest measured pixel (in image widths, so independent of the resolution) and of the
predicted depth. Per regime the calibration keeps

- the empirical quantiles of ``u`` (split-conformal: the true depth lies below
  :meth:`Calibration.lower_bound` ``(q)`` with probability ``q`` on frames like those
  it was fitted on), and
- a sigma scale ``s``, so that ``s * sigma`` holds about 68 % of the errors within one
  sigma and 95 % within two (for heavy tails both cannot hold; :func:`sigma_scale`).

Regimes with fewer than ``min_count`` fit pixels take the values of all hole pixels
pooled. The calibration is a small plain dict (:meth:`Calibration.to_dict`) stored in
a checkpoint's metadata under ``"calibration"``, or in a JSON file beside the
checkpoint (:func:`save_calibration`, :func:`load_calibration`; ``pdcmap calibrate
--out FILE.json``), which records the SHA-256 of the checkpoint it was fitted for
(:func:`check_checkpoint`).

>>> samples = CalibrationSamples()                                # doctest: +SKIP
>>> samples.add(raw_depth, completed, sigma, true_depth)           # doctest: +SKIP
>>> cal = fit_calibration(samples)                                 # doctest: +SKIP
>>> sigma_c = cal.calibrated_sigma(raw_depth, completed, sigma)    # doctest: +SKIP
>>> lower = cal.lower_bound(raw_depth, completed, sigma, q=0.1)    # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from scipy import ndimage
from tqdm import tqdm

from pdcmap.errors import CheckpointError, ConfigError, DataError
from pdcmap.io_utils import atomic_write_text, read_text

FORMAT = "pdcmap-calibration"
VERSION = 1
SPACES = ("log", "linear")
#: Features a hole regime may be binned by (see :func:`hole_features`).
FEATURES = ("dist", "depth", "rel_sigma", "ratio")
#: Quantile levels stored per regime (0.5 % steps in the tails, 1 % between).
LEVELS = tuple(float(v) for v in np.round(np.concatenate([
    [0.0025, 0.005, 0.01, 0.015, 0.02, 0.03, 0.04], np.arange(0.05, 0.951, 0.01),
    [0.96, 0.97, 0.98, 0.985, 0.99, 0.995, 0.9975]]), 4))
#: Gaussian shares within one and two sigma, what :attr:`Calibration.scales` aim at.
GAUSS_1SIGMA = 0.6827
GAUSS_2SIGMA = 0.9545
#: No hole bins by default (one regime for measured pixels, one for holes): bins by
#: distance to the nearest measurement, relative sigma or the ratio to the nearest
#: measured depth fitted the training generator's validation frames better but covered
#: the held-out style's dev split worse; bins of the completed depth in metres covered
#: it better but are bound to the synthetic sensor's range and scene sizes (model card,
#: "Calibration").
DEFAULT_BINS: dict[str, tuple[float, ...]] = {}


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Pixels with a measurement (finite and positive)."""
    depth = np.asarray(depth)
    return np.isfinite(depth) & (depth > 0)


def nearest_measurement(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of every pixel to the nearest measured pixel, in image widths, and
    that pixel's depth.

    Parameters
    ----------
    raw : ndarray, (H, W)
        Raw depth (0 or NaN = no measurement).

    Returns
    -------
    dist, depth : ndarray, (H, W) float32
        ``dist`` 0 on measured pixels; ``inf`` (and depth NaN) everywhere when nothing
        is measured.
    """
    raw = np.asarray(raw, np.float32)
    measured = valid_depth(raw)
    if not measured.any():
        return np.full(measured.shape, np.inf, np.float32), np.full(measured.shape, np.nan, np.float32)
    dist, (iy, ix) = ndimage.distance_transform_edt(~measured, return_indices=True)
    return (dist / measured.shape[1]).astype(np.float32), raw[iy, ix]


def hole_distance(raw: np.ndarray) -> np.ndarray:
    """Distance of every pixel to the nearest measured pixel, in image widths
    (:func:`nearest_measurement`)."""
    return nearest_measurement(raw)[0]


def hole_features(raw: np.ndarray, depth: np.ndarray, sigma: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """What a regime is decided by, all (H, W): ``measured`` (bool), ``dist`` (image
    widths to the nearest measurement), ``depth`` (the completed depth, metres),
    ``ratio`` (the completed depth over the nearest measured depth: how far the network
    extrapolates beyond what is measured, scale-free) and, with ``sigma``,
    ``rel_sigma`` (the network's sigma over the completed depth)."""
    dist, near = nearest_measurement(raw)
    depth = np.asarray(depth, np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.isfinite(near) & (near > 0), depth / near, np.inf).astype(np.float32)
    out = {"measured": valid_depth(raw), "dist": dist, "depth": depth, "ratio": ratio}
    if sigma is not None:
        out["rel_sigma"] = relative_sigma(depth, sigma)
    return out


def relative_sigma(depth: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``sigma / depth`` (inf where the completed depth is not positive)."""
    depth = np.asarray(depth, np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(depth > 0, np.asarray(sigma, np.float32) / depth, np.inf).astype(np.float32)


def normalised_error(depth: np.ndarray, sigma: np.ndarray, true: np.ndarray, space: str = "log") -> np.ndarray:
    """Signed normalised error ``u`` (positive = completed depth beyond the true one).

    ``space="log"``: ``log(depth / true) * depth / sigma`` (the log error over the
    relative sigma: scale-free, and a lower bound built from it stays positive);
    ``"linear"``: ``(depth - true) / sigma``. Both agree for small errors.
    """
    depth = np.asarray(depth, np.float64)
    sigma = np.asarray(sigma, np.float64)
    true = np.asarray(true, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):  # invalid pixels become NaN / inf
        if space == "log":
            return np.log(depth / true) * depth / sigma
        if space == "linear":
            return (depth - true) / sigma
    raise ValueError(f"space must be one of {SPACES}, got {space!r}")


def depth_at_error(depth: np.ndarray, sigma: np.ndarray, u: np.ndarray, space: str = "log") -> np.ndarray:
    """The true depth whose normalised error would be ``u`` (inverse of :func:`normalised_error`)."""
    depth = np.asarray(depth, np.float64)
    sigma = np.asarray(sigma, np.float64)
    if space == "log":
        rel = sigma / np.maximum(depth, 1e-9)
        return depth * np.exp(-np.asarray(u) * rel)
    if space == "linear":
        return np.maximum(depth - np.asarray(u) * sigma, 0.0)
    raise ValueError(f"space must be one of {SPACES}, got {space!r}")


def weighted_quantile(values: np.ndarray, levels: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Quantiles of ``values`` at ``levels`` (in [0, 1]), each value counting ``weights``
    (None: equally; then this is ``np.quantile``). Weighted: the inverse of the
    weighted empirical CDF, linear between the mid-points of the sorted values."""
    values = np.asarray(values, np.float64)
    if weights is None:
        return np.quantile(values, levels)
    order = np.argsort(values)
    v, w = values[order], np.asarray(weights, np.float64)[order]
    cdf = (np.cumsum(w) - 0.5 * w) / w.sum()
    return np.interp(levels, cdf, v)


def sigma_scale(abs_u: np.ndarray, weights: np.ndarray | None = None) -> float:
    """The sigma factor ``s = sqrt(Q(0.683) * Q(0.954) / 2)`` of ``|u|``.

    ``abs_u`` are ``|error| / sigma`` of the fit pixels (each counting ``weights``,
    default equally). ``Q(0.683)`` makes 68.3 % fall within one sigma, ``Q(0.954) / 2``
    95.4 % within two; for Gaussian errors whose true standard deviation is ``k`` times
    the predicted one both are ``k``. For heavy tails they differ and no one factor
    meets both; their geometric mean is the compromise, and (unlike minimising the
    two misses, which jumps between the two when the errors are a mixture of small
    ones and gross overshoots) it moves continuously with the data.
    """
    abs_u = np.asarray(abs_u, np.float64)
    w = None if weights is None else np.asarray(weights, np.float64)
    keep = np.isfinite(abs_u) & (True if w is None else w > 0)
    if not np.any(keep):
        return 1.0
    q1, q2 = weighted_quantile(abs_u[keep], np.array([GAUSS_1SIGMA, GAUSS_2SIGMA]),
                               None if w is None else w[keep])
    s = math.sqrt(max(q1, 0.0) * max(q2, 0.0) / 2.0)
    return s if s > 0 and math.isfinite(s) else 1.0


@dataclass
class CalibrationSamples:
    """Fit pixels gathered frame by frame (:meth:`add`), bounded in memory.

    Parameters
    ----------
    keep_measured : float
        Share of measured pixels kept (they are many and alike).
    keep_holes : float
        Share of hole pixels kept (the same in every frame, so that frames with large
        holes keep their weight).
    seed : int
        Seed of the subsampling.
    """

    keep_measured: float = 0.05
    keep_holes: float = 1.0
    seed: int = 0
    n_frames: int = 0
    _parts: dict[str, list[np.ndarray]] = field(default_factory=dict, repr=False)
    _rng: np.random.Generator | None = field(default=None, repr=False)

    KEYS = ("depth", "sigma", "true", "measured", "dist", "ratio", "group")

    def add(self, raw: np.ndarray, depth: np.ndarray, sigma: np.ndarray, true: np.ndarray,
            features: Mapping[str, np.ndarray] | None = None, group: int = 0) -> int:
        """Add one frame: raw depth (input), completed depth, sigma, true depth; all (H, W).

        Pixels without a valid true depth, completed depth or sigma are skipped.
        ``group`` names the frame's sequence (for ``fit_calibration(balance=True)``).
        Returns the number of pixels kept.
        """
        if self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        shapes = {np.shape(a) for a in (raw, depth, sigma, true)}
        if len(shapes) != 1:
            raise ValueError(f"raw, completed depth, sigma and true depth differ in shape: {sorted(shapes)}")
        f = dict(features) if features is not None else hole_features(raw, depth)
        ok = valid_depth(true) & valid_depth(depth) & valid_depth(sigma) & np.isfinite(f["dist"])
        holes = np.flatnonzero(ok & ~f["measured"])
        if self.keep_holes < 1.0:
            holes = holes[self._rng.random(holes.size) < self.keep_holes]
        meas = np.flatnonzero(ok & f["measured"])
        meas = meas[self._rng.random(meas.size) < self.keep_measured]
        idx = np.concatenate([holes, meas])
        values = {"depth": depth, "sigma": sigma, "true": true, "measured": f["measured"], "dist": f["dist"],
                  "ratio": f["ratio"], "group": np.full(np.shape(depth), group, np.int32)}
        for key in self.KEYS:
            self._parts.setdefault(key, []).append(np.asarray(values[key]).ravel()[idx])
        self.n_frames += 1
        return int(idx.size)

    def arrays(self) -> dict[str, np.ndarray]:
        """All kept pixels: ``depth``, ``sigma``, ``true``, ``measured``, ``dist``,
        ``ratio``, ``group`` (1-D)."""
        if not self._parts:
            empty = {"measured": bool, "group": np.int32}
            return {k: np.zeros(0, empty.get(k, np.float32)) for k in self.KEYS}
        return {k: np.concatenate(v) for k, v in self._parts.items()}

    def __len__(self) -> int:
        return int(sum(p.size for p in self._parts.get("depth", [])))


def regime_index(measured: np.ndarray, features: Mapping[str, np.ndarray],
                 bins: Mapping[str, tuple[float, ...]]) -> np.ndarray:
    """Regime of every pixel: 0 measured, ``1 + flat bin index`` for holes.

    Hole bins are the product of the bins of each feature in ``bins`` (in the order
    given), e.g. ``{"dist": (0.01, 0.03), "depth": (6.0,)}`` makes 3 x 2 hole regimes.
    """
    measured = np.asarray(measured, bool)
    flat = np.zeros(measured.shape, np.int64)
    for name, edges in bins.items():
        b = np.searchsorted(np.asarray(edges, np.float64), np.asarray(features[name], np.float64), side="right")
        flat = flat * (len(edges) + 1) + b
    return np.where(measured, 0, 1 + flat)


def n_regimes(bins: Mapping[str, tuple[float, ...]]) -> int:
    """Number of regimes (measured + every hole bin)."""
    return 1 + int(np.prod([len(e) + 1 for e in bins.values()], dtype=np.int64))


@dataclass
class Calibration:
    """Per-regime sigma scales and quantiles of the signed normalised error.

    Attributes
    ----------
    bins : dict feature -> tuple of float
        Bin edges of the hole regimes (features of :data:`FEATURES`).
    space : {"log", "linear"}
        How the error is normalised (:func:`normalised_error`).
    levels : ndarray, (L,)
        Quantile levels.
    quantiles : ndarray, (R, L)
        Quantiles of ``u`` per regime (non-decreasing along L).
    scales : ndarray, (R,)
        Sigma factor per regime.
    counts : ndarray, (R,)
        Fit pixels per regime (those below ``min_count`` hold the pooled hole values).
    info : dict
        What it was fitted on and its coverage there (free-form, plain types).
    """

    bins: dict[str, tuple[float, ...]]
    space: str
    levels: np.ndarray
    quantiles: np.ndarray
    scales: np.ndarray
    counts: np.ndarray
    info: dict = field(default_factory=dict)

    def regimes(self, raw: np.ndarray, depth: np.ndarray, sigma: np.ndarray,
                features: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        """Regime index of every pixel of a frame (``raw`` input depth, ``depth``
        completed, ``sigma`` the network's); ``features`` of :func:`hole_features`
        (computed when not given)."""
        f = dict(features) if features is not None else hole_features(raw, depth, sigma)
        if "rel_sigma" in self.bins and "rel_sigma" not in f:
            f["rel_sigma"] = relative_sigma(depth, sigma)
        return regime_index(f["measured"], f, self.bins)

    def calibrated_sigma(self, raw: np.ndarray, depth: np.ndarray, sigma: np.ndarray,
                         features: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        """``sigma`` times its regime's scale, (H, W) float32 metres."""
        r = self.regimes(raw, depth, sigma, features)
        return (np.asarray(sigma, np.float32) * self.scales[r].astype(np.float32)).astype(np.float32)

    def error_quantile(self, regime: np.ndarray, level: float) -> np.ndarray:
        """Quantile ``level`` of the normalised error in each pixel's regime."""
        lv = self.levels
        if not (lv[0] <= level <= lv[-1]):
            raise ValueError(f"quantile level must lie in [{lv[0]}, {lv[-1]}], got {level}")
        per_regime = np.array([np.interp(level, lv, self.quantiles[i]) for i in range(len(self.scales))])
        return per_regime[np.asarray(regime)]

    def lower_bound(self, raw: np.ndarray, depth: np.ndarray, sigma: np.ndarray, q: float = 0.1,
                    features: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        """Depth below which the true depth lies with probability ``q``, (H, W) float32 metres.

        ``sigma`` is the network's (uncalibrated) sigma: the quantiles were fitted on it.
        """
        q = float(q)
        if not 0.0 < q < 1.0:
            raise ValueError(f"q must lie in (0, 1), got {q}")
        u = self.error_quantile(self.regimes(raw, depth, sigma, features), 1.0 - q)
        lb = depth_at_error(depth, sigma, u, self.space)
        return np.where(np.isfinite(lb), lb, 0.0).astype(np.float32)

    # -- storage --------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain types only (what a checkpoint's metadata holds)."""
        return {
            "format": FORMAT, "version": VERSION, "space": self.space,
            "bins": {k: [float(v) for v in e] for k, e in self.bins.items()},
            "levels": [float(v) for v in self.levels],
            "quantiles": [[float(v) for v in row] for row in self.quantiles],
            "scales": [float(v) for v in self.scales],
            "counts": [int(v) for v in self.counts],
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, data: Any, where: str | Path | None = None) -> "Calibration":
        """Rebuild from :meth:`to_dict`; every field is checked.

        Raises
        ------
        CheckpointError
            Naming ``where``, for a missing, truncated or inconsistent field.
        """
        def bad(problem: str) -> CheckpointError:
            return CheckpointError(where, f"its calibration is corrupt: {problem}; fit it again with "
                                          "`pdcmap calibrate`")

        if not isinstance(data, Mapping):
            raise bad(f"expected a dict, got {type(data).__name__}")
        if data.get("format") != FORMAT:
            raise bad(f"format is {data.get('format')!r}, not {FORMAT!r}")
        if data.get("version") != VERSION:
            raise CheckpointError(where, f"calibration version {data.get('version')!r} is not supported "
                                         f"(this pdcmap reads version {VERSION})")
        missing = [k for k in ("space", "bins", "levels", "quantiles", "scales", "counts") if k not in data]
        if missing:
            raise bad(f"lacks {', '.join(missing)}")
        if data["space"] not in SPACES:
            raise bad(f"unknown space {data['space']!r}")
        bins = data["bins"]
        if not isinstance(bins, Mapping) or any(k not in FEATURES for k in bins):
            raise bad(f"bins must be a dict over {FEATURES}, got {bins!r}")
        try:
            bins = {str(k): tuple(float(v) for v in e) for k, e in bins.items()}
            levels = np.asarray(data["levels"], np.float64)
            quantiles = np.asarray(data["quantiles"], np.float64)
            scales = np.asarray(data["scales"], np.float64)
            counts = np.asarray(data["counts"], np.int64)
        except (TypeError, ValueError) as exc:
            raise bad(f"non-numeric entries ({exc})") from None
        for name, edges in bins.items():
            if not all(math.isfinite(v) for v in edges) or list(edges) != sorted(set(edges)):
                raise bad(f"bin edges of {name!r} are not finite and increasing: {edges}")
        r = n_regimes(bins)
        if levels.ndim != 1 or levels.size < 2 or np.any(np.diff(levels) <= 0) or levels[0] <= 0 or levels[-1] >= 1:
            raise bad("quantile levels are not increasing within (0, 1)")
        if quantiles.shape != (r, levels.size):
            raise bad(f"quantiles have shape {quantiles.shape}, expected {(r, levels.size)} "
                      f"({r} regimes x {levels.size} levels)")
        if scales.shape != (r,) or counts.shape != (r,):
            raise bad(f"scales / counts have shapes {scales.shape} / {counts.shape}, expected ({r},)")
        if not np.all(np.isfinite(quantiles)) or np.any(np.diff(quantiles, axis=1) < 0):
            raise bad("quantiles are not finite and non-decreasing")
        if not np.all(np.isfinite(scales)) or np.any(scales <= 0):
            raise bad("sigma scales must be finite and positive")
        info = data.get("info", {})
        return cls(bins, str(data["space"]), levels, quantiles, scales, counts,
                   dict(info) if isinstance(info, Mapping) else {})

    def fingerprint(self) -> str:
        """A short digest of the fitted values (what a completion folder records)."""
        payload = json.dumps({k: v for k, v in self.to_dict().items() if k != "info"}, sort_keys=True)
        return hashlib.sha1(payload.encode()).hexdigest()[:12]

    def summary(self) -> str:
        """One line per regime: name, fit pixels, sigma scale, 10 / 50 / 90 % of ``u``."""
        lines = [f"calibration ({self.space} space), bins {self.bins}"]
        for i, name in enumerate(regime_names(self.bins)):
            q = [np.interp(p, self.levels, self.quantiles[i]) for p in (0.1, 0.5, 0.9)]
            lines.append(f"  {name:<40} n={int(self.counts[i]):>9}  scale={self.scales[i]:6.3f}  "
                         f"u10/50/90={q[0]:+.2f}/{q[1]:+.2f}/{q[2]:+.2f}")
        return "\n".join(lines)


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes (what a calibration file records of its checkpoint)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_calibration(calibration: Calibration, path: str | Path) -> Path:
    """Write ``calibration`` as a JSON file (atomically); returns ``path``."""
    atomic_write_text(path, json.dumps(calibration.to_dict(), indent=1) + "\n")
    return Path(path)


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file of :func:`save_calibration`.

    Raises
    ------
    DataError
        The file is missing or unreadable.
    CheckpointError
        Naming the file: not JSON (e.g. truncated), or a missing or inconsistent field.
    """
    text = read_text(path, "calibration file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CheckpointError(path, f"is not a calibration file: invalid JSON ({exc}); truncated? fit it again "
                                    "with `pdcmap calibrate --out FILE.json`") from None
    return Calibration.from_dict(data, path)


def check_checkpoint(calibration: Calibration, checkpoint: str | Path, where: str | Path | None = None) -> None:
    """Refuse to apply ``calibration`` (read from ``where``) to a checkpoint other than
    the one it was fitted for (``info["checkpoint_sha256"]``; a calibration without it
    is not checked).

    Raises
    ------
    ConfigError
        The checkpoint file's SHA-256 differs from the recorded one.
    """
    want = calibration.info.get("checkpoint_sha256")
    if want is None:
        return
    have = file_sha256(checkpoint)
    if have != want:
        raise ConfigError(f"{where or 'the calibration'} was fitted for another checkpoint (SHA-256 {want[:12]}..., "
                          f"{calibration.info.get('checkpoint', '?')}), not {checkpoint} ({have[:12]}...); fit one "
                          "for it with `pdcmap calibrate`")


def regime_names(bins: Mapping[str, tuple[float, ...]]) -> list[str]:
    """Readable names of the regimes of :func:`regime_index`, in index order."""
    def ranges(edges):
        e = [-math.inf, *edges, math.inf]
        return [f"[{a:g}, {b:g})" for a, b in zip(e[:-1], e[1:])]

    names = [""]
    for name, edges in bins.items():
        names = [f"{prefix}{' ' if prefix else ''}{name} {r}" for prefix in names for r in ranges(edges)]
    return ["measured", *[f"hole {n}" for n in names]]


def fit_calibration(samples: CalibrationSamples | Mapping[str, np.ndarray],
                    bins: Mapping[str, tuple[float, ...]] | None = None, space: str = "log",
                    min_count: int = 2000, info: Mapping[str, Any] | None = None,
                    balance: bool = False) -> Calibration:
    """Fit a :class:`Calibration` to validation pixels.

    Parameters
    ----------
    samples : CalibrationSamples or dict of 1-D arrays
        ``depth`` (completed), ``sigma``, ``true`` (metres), ``measured`` (bool),
        ``dist`` (image widths to the nearest measurement), and any other binned feature.
    bins : dict, optional
        Hole regimes (:func:`regime_index`); default :data:`DEFAULT_BINS`.
    space : {"log", "linear"}
    min_count : int
        Regimes with fewer fit pixels take the pooled hole values.
    info : dict, optional
        Stored with the calibration (what it was fitted on).
    balance : bool
        Weigh every ``group`` (sequence) the same within each regime, instead of every
        pixel: a few sequences with many hole pixels then do not set the quantiles.

    Raises
    ------
    ValueError
        No hole pixel to fit, an unknown feature or space.
    """
    bins = {k: tuple(float(v) for v in e) for k, e in (DEFAULT_BINS if bins is None else bins).items()}
    for name in bins:
        if name not in FEATURES:
            raise ValueError(f"unknown regime feature {name!r}; known: {FEATURES}")
    if space not in SPACES:
        raise ValueError(f"space must be one of {SPACES}, got {space!r}")
    a = samples.arrays() if isinstance(samples, CalibrationSamples) else dict(samples)
    a.setdefault("rel_sigma", relative_sigma(a["depth"], a["sigma"]))
    measured = np.asarray(a["measured"], bool)
    if not (~measured).any():
        raise ValueError("no hole pixel to fit the calibration on")
    u = normalised_error(a["depth"], a["sigma"], a["true"], space)
    abs_lin = np.abs(normalised_error(a["depth"], a["sigma"], a["true"], "linear"))
    ok = np.isfinite(u) & np.isfinite(abs_lin)
    regime = regime_index(measured, a, bins)
    levels = np.asarray(LEVELS)
    r = n_regimes(bins)
    group = np.asarray(a["group"]) if balance and "group" in a else None

    def fit(sel: np.ndarray) -> tuple[np.ndarray, float]:
        w = None
        if group is not None:  # each group weighs the same among the selected pixels
            _, inverse, n = np.unique(group[sel], return_inverse=True, return_counts=True)
            w = 1.0 / n[inverse]
        return weighted_quantile(u[sel], levels, w), sigma_scale(abs_lin[sel], w)

    pooled_q, pooled_s = fit(ok & ~measured)
    quantiles = np.tile(pooled_q, (r, 1))
    scales = np.full(r, pooled_s)
    counts = np.bincount(regime[ok], minlength=r)[:r]
    for i in range(r):
        if counts[i] >= min_count:
            quantiles[i], scales[i] = fit(ok & (regime == i))
    if counts[0] < min_count:  # measured pixels never borrow the holes' (far wider) errors
        scales[0], quantiles[0] = 1.0, fit(ok & measured)[0] if (ok & measured).any() else pooled_q
    quantiles = np.maximum.accumulate(quantiles, axis=1)
    return Calibration(bins, space, levels, quantiles, scales, counts, dict(info or {}))


def coverage(depth: np.ndarray, sigma: np.ndarray, true: np.ndarray, lower: Mapping[float, np.ndarray] | None = None,
             ks: tuple[float, ...] = (1.0, 2.0)) -> dict[str, float]:
    """Shares of pixels within ``k`` sigma (``within_1sigma``, ...), and, for each lower
    bound ``lower[q]``, the share of true depths at or above it (``above_lb_q0.1``;
    nominal ``1 - q``). All arrays are 1-D over the same pixels."""
    err = np.abs(np.asarray(depth, np.float64) - np.asarray(true, np.float64))
    sigma = np.asarray(sigma, np.float64)
    out: dict[str, float] = {"n_pixels": int(err.size)}
    for k in ks:
        out[f"within_{k:g}sigma"] = float(np.mean(err <= k * sigma)) if err.size else float("nan")
    for q, lb in (lower or {}).items():
        out[f"above_lb_q{q:g}"] = float(np.mean(np.asarray(true) >= np.asarray(lb))) if err.size else float("nan")
    return out


def hole_coverage(samples: CalibrationSamples | Mapping[str, np.ndarray], calibration: "Calibration | None" = None,
                  qs: tuple[float, ...] = (0.05, 0.1, 0.2)) -> dict[str, float]:
    """:func:`coverage` of the hole pixels of ``samples``: of the network's own sigma
    (``calibration=None``, no lower bounds), or calibrated, with lower bounds at ``qs``."""
    a = samples.arrays() if isinstance(samples, CalibrationSamples) else dict(samples)
    holes = ~np.asarray(a["measured"], bool)
    sub = {k: np.asarray(v)[holes] for k, v in a.items()}
    if calibration is None:
        return coverage(sub["depth"], sub["sigma"], sub["true"])
    features = {k: sub[k] for k in ("measured", "dist", "depth", "ratio") if k in sub}
    sigma = calibration.calibrated_sigma(None, sub["depth"], sub["sigma"], features)
    lower = {q: calibration.lower_bound(None, sub["depth"], sub["sigma"], q, features) for q in qs}
    return coverage(sub["depth"], sigma, sub["true"], lower)


def collect_samples(method: Any, sequences: list, stride: int = 1, max_frames: int | None = None,
                    batch_size: int = 4, samples: CalibrationSamples | None = None,
                    progress: bool = True) -> CalibrationSamples:
    """Run ``method`` (``complete_batch(rgbs, depths)`` with its *own* sigma, e.g. a
    pipeline loaded with ``calibrated=False``) on frames with ground truth and gather
    the fit pixels.

    Raises
    ------
    DataError
        A sequence or frame without ground-truth depth.
    """
    if getattr(method, "calibration", None) is not None:
        raise ValueError("fit a calibration on the network's own sigma: load the pipeline with calibrated=False")
    samples = samples if samples is not None else CalibrationSamples()
    plan = []
    for g, seq in enumerate(sequences):
        if not seq.has_ground_truth:
            raise DataError(seq.location, "has no ground-truth depth (depth_gt); a calibration is fitted on "
                                          "frames with ground truth (e.g. `pdcmap make-dataset` validation scenes)")
        idx = list(range(0, len(seq), stride))
        plan += [(g, seq, i) for i in (idx[:max_frames] if max_frames is not None else idx)]
    with tqdm(total=len(plan), desc="calibrate", unit="frame", disable=not progress) as bar:
        for lo in range(0, len(plan), batch_size):
            chunk = plan[lo:lo + batch_size]
            frames = [seq[i] for _, seq, i in chunk]
            for (_, seq, i), f in zip(chunk, frames):
                if f.depth_gt is None:
                    raise DataError(seq.location, f"frame {i} has no ground-truth depth")
            outputs = method.complete_batch([f.rgb for f in frames], [f.depth for f in frames])
            for (g, _, _), f, (depth, sigma) in zip(chunk, frames, outputs):
                samples.add(f.depth, depth, sigma, f.depth_gt, group=g)
            bar.update(len(chunk))
    return samples


def calibrate_method(method: Any, sequences: list, bins: Mapping[str, tuple[float, ...]] | None = None,
                     space: str = "log", min_count: int = 2000, balance: bool = False, stride: int = 1,
                     max_frames: int | None = None, batch_size: int = 4, keep_measured: float = 0.05,
                     info: Mapping[str, Any] | None = None, progress: bool = True) -> "Calibration":
    """Fit a :class:`Calibration` of ``method`` (its own sigma) on ``sequences`` with
    ground truth: :func:`collect_samples`, :func:`fit_calibration`, and the hole-pixel
    coverage of the fit frames before and after, stored in its ``info``
    (``hole_coverage_before`` / ``hole_coverage_after``) with ``n_frames`` and
    ``n_pixels``.
    """
    samples = collect_samples(method, sequences, stride=stride, max_frames=max_frames, batch_size=batch_size,
                              samples=CalibrationSamples(keep_measured=keep_measured), progress=progress)
    before = hole_coverage(samples)
    info = {**(info or {}), "n_frames": samples.n_frames, "n_pixels": len(samples)}
    calibration = fit_calibration(samples, bins=bins, space=space, min_count=min_count, info=info, balance=balance)
    calibration.info["hole_coverage_before"] = before
    calibration.info["hole_coverage_after"] = hole_coverage(samples, calibration)
    return calibration
