"""Evaluate completion methods against ground-truth depth (``pdcmap eval-completion``).

Every method (the network of a checkpoint, a classical baseline, or anything with
``complete(rgb, depth) -> (depth, sigma)``) runs on the same frames; its metrics
(:mod:`pdcmap.completion.metrics`) are pooled over all frames of all sequences, on three
pixel sets:

- ``all``: every pixel with valid ground truth;
- ``holes``: raw depth invalid, ground truth valid (what completion is for);
- ``valid``: raw depth and ground truth valid (reported for the sigma ratio
  holes / valid, and in ``results.json``);
- ``range_holes`` / ``other_holes``: the holes whose cause (synthetic frames'
  ``hole_cause``) is the sensor's range, and all other holes (material, grazing,
  shadow, edge). Range holes are what completion must extrapolate far into; the others
  sit next to measured surfaces. Empty for frames without hole causes (real data).
- optionally the hole pixels per bin of their true depth
  (:attr:`CompletionEvalConfig.depth_bins`, ``holes_by_depth`` in ``results.json``).

:meth:`CompletionEvaluation.write` puts a Markdown table in the style of the paper's
Table I (``results.md``), the sparsification plots (method, oracle, random;
``sparsification_<method>_<region>.png``) and every number in ``results.json`` into the
output folder.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from tqdm import tqdm

from pdcmap.completion.methods import complete_many
from pdcmap.completion.metrics import (
    CALIBRATION_KS,
    DELTA_NAMES,
    OVERSHOOT_TOLERANCE,
    SPARSIFICATION_FRACTIONS,
    CompletionMetrics,
    Sparsification,
    ssim_map,
    valid_depth,
)
from pdcmap.data.frame import HOLE_RANGE, Sequence
from pdcmap.data.hide import HiddenSequence, parse_hide_mode
from pdcmap.errors import ConfigError, DataError
from pdcmap.io_utils import atomic_write_text, write_figure_png

REGIONS: tuple[str, ...] = ("all", "holes", "valid", "range_holes", "other_holes")
REGION_TITLES = {
    "all": "All pixels with valid ground truth",
    "holes": "Hole pixels (raw depth invalid, ground truth valid)",
    "valid": "Measured pixels (raw depth and ground truth valid)",
    "range_holes": "Range holes (no depth because outside the sensor's range: beyond its maximum or "
                   "nearer than its minimum)",
    "other_holes": "Other holes (material, grazing, shadow, edge)",
}
TABLE_REGIONS: tuple[str, ...] = ("all", "holes", "range_holes", "other_holes")
CONVENTION = (
    "Metrics on pixels with valid ground truth, pooled over all frames (every pixel weighs the same). "
    "Error = predicted - true depth (m); a pixel left without prediction counts as depth 0. "
    "delta_t: share with max(p/g, g/p) < t. SSIM: 11x11 Gaussian window, sigma 1.5, on metres (L = 1 m). "
    "AUSE: remove f = 0..0.99 of pixels by largest predicted sigma, RMSE (MAE) of the rest normalised by its "
    "value at f = 0, minus the oracle curve (ordered by true error), trapezoid over f; 'random' is the AUSE of a "
    "seeded random order. Calibration: share of pixels with |error| <= k sigma (Gaussian: 68.3/95.4/99.7 %)."
)


@dataclass
class CompletionEvalConfig:
    """Settings of a completion evaluation (``pdcmap eval-completion``).

    Raises :class:`~pdcmap.errors.ConfigError` (a ``ValueError``) for a stride, frame
    limit or batch size below 1.

    Attributes
    ----------
    seed : int
        Seed of the random sparsification order and of pixel subsampling.
    max_pixels : int or None
        Bound on the pixels kept per method and region for sparsification (uniform
        subsample beyond it; None = keep all).
    max_frames : int or None
        Evaluate at most this many frames per sequence (after ``stride``).
    stride : int
        Use every ``stride``-th frame.
    batch_size : int
        Frames per call of a method.
    depth_bins : tuple of float or None
        Ascending depth edges (m, ``inf`` allowed as the last): the hole pixels are also
        scored per bin ``[edge_k, edge_k+1)`` of their true depth (None = no bins).
    """

    seed: int = 0
    max_pixels: int | None = 5_000_000
    max_frames: int | None = None
    stride: int = 1
    batch_size: int = 1
    depth_bins: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.stride < 1:
            raise ConfigError(f"stride must be at least 1, got {self.stride}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ConfigError(f"max_frames must be at least 1, got {self.max_frames}")
        if self.batch_size < 1:
            raise ConfigError(f"batch_size must be at least 1, got {self.batch_size}")
        if self.depth_bins is not None:
            edges = np.asarray(self.depth_bins, dtype=np.float64)
            if edges.size < 2 or np.isnan(edges).any() or edges[0] < 0 or np.any(np.diff(edges) <= 0):
                raise ConfigError(f"depth_bins must be at least two ascending depths >= 0, got {self.depth_bins}")
            self.depth_bins = tuple(float(e) for e in edges)


@dataclass
class MethodResult:
    """Pooled metrics of one method (an accumulator per region, and one per depth bin of
    the hole pixels when :attr:`CompletionEvalConfig.depth_bins` is set) and its timing."""

    name: str
    regions: dict[str, CompletionMetrics]
    seconds: float = 0.0
    n_frames: int = 0
    depth_bins: tuple[float, ...] = ()
    bins: list[CompletionMetrics] = field(default_factory=list)

    def sparsification(self, region: str) -> Sparsification | None:
        """Sparsification curves of ``region``."""
        return self.regions[region].sparsification()

    def metrics(self, region: str) -> dict[str, float | int]:
        """Pooled metrics of ``region`` (see :meth:`CompletionMetrics.result`)."""
        return self.regions[region].result()

    def bin_metrics(self) -> list[dict[str, Any]]:
        """Pooled metrics of the hole pixels per depth bin: ``{"depth_m": [lo, hi], **result}``
        (empty without depth bins)."""
        return [{"depth_m": [lo, hi], **acc.result()}
                for lo, hi, acc in zip(self.depth_bins[:-1], self.depth_bins[1:], self.bins)]


def _frame_indices(n: int, config: CompletionEvalConfig) -> list[int]:
    idx = list(range(0, n, config.stride))
    return idx[: config.max_frames] if config.max_frames is not None else idx


def evaluate_completion(
    sequences: list[Sequence],
    methods: Mapping[str, Any],
    config: CompletionEvalConfig | None = None,
    progress: bool = True,
) -> "CompletionEvaluation":
    """Run every method on every (selected) frame and pool the metrics.

    Parameters
    ----------
    sequences : list of Sequence
        Sequences whose frames carry ``depth_gt``.
    methods : mapping name -> method
        Objects with ``complete(rgb, depth) -> (depth, sigma)`` (and optionally
        ``complete_batch``).
    config : CompletionEvalConfig, optional
    progress : bool
        Show a progress bar over frames.

    Raises
    ------
    DataError
        A sequence without ground-truth depth, or a frame missing it.
    """
    config = config or CompletionEvalConfig()
    if not sequences:
        raise ValueError("no sequence to evaluate")
    if not methods:
        raise ValueError("no method to evaluate")
    for seq in sequences:
        if not seq.has_ground_truth:
            raise DataError(seq.location, "has no ground-truth depth (depth_gt); completion "
                                                            "metrics need it (e.g. a synthetic sequence from "
                                                            "`pdcmap synth`)")
    def metrics() -> CompletionMetrics:
        return CompletionMetrics(SPARSIFICATION_FRACTIONS, config.seed, config.max_pixels)

    edges = config.depth_bins or ()
    results = {
        name: MethodResult(name, {r: metrics() for r in REGIONS}, depth_bins=edges,
                           bins=[metrics() for _ in edges[1:]])
        for name in methods
    }
    plan = [(s, i) for s, seq in enumerate(sequences) for i in _frame_indices(len(seq), config)]
    with tqdm(total=len(plan), desc="eval-completion", unit="frame", disable=not progress) as bar:
        for start in range(0, len(plan), config.batch_size):
            chunk = plan[start:start + config.batch_size]
            frames = [sequences[s][i] for s, i in chunk]
            for frame, (s, i) in zip(frames, chunk):
                if frame.depth_gt is None:
                    raise DataError(sequences[s].location,
                                    f"frame {i} has no ground-truth depth")
            rgbs = [f.rgb for f in frames]
            raws = [f.depth for f in frames]
            for name, method in methods.items():
                t0 = time.perf_counter()
                outputs = complete_many(method, rgbs, raws, name, intrinsics=[f.intrinsics for f in frames],
                                        poses=[f.T_WC for f in frames])
                res = results[name]
                res.seconds += time.perf_counter() - t0
                res.n_frames += len(frames)
                for frame, (pred, sigma) in zip(frames, outputs):
                    focal = None if frame.intrinsics is None else (frame.intrinsics.fx, frame.intrinsics.fy)
                    _add_frame(res, frame.depth, frame.depth_gt, pred, sigma, frame.hole_cause, focal)
            bar.update(len(chunk))
    names = [seq.location for seq in sequences]
    return CompletionEvaluation(results, [str(n) for n in names], len(plan), config)


def evaluate_hidden(sequence: Sequence, hide_modes: list[str], methods: Mapping[str, Any],
                    config: CompletionEvalConfig | None = None, seed: int = 0
                    ) -> dict[str, dict[str, MethodResult]]:
    """:func:`evaluate_completion` on a sequence's own measured depth, hidden one way at a
    time (a real sequence's protocol: :class:`pdcmap.data.hide.HiddenSequence`).

    Parameters
    ----------
    sequence : Sequence
    hide_modes : list of str
        Hide modes by name (:func:`pdcmap.data.hide.parse_hide_mode`: ``range:2``,
        ``transplant``, ...).
    methods, config
        As :func:`evaluate_completion`.
    seed : int
        Seed of the hidden masks.

    Returns
    -------
    dict
        Mode name -> method name -> :class:`MethodResult` (its ``holes`` region: the
        hidden pixels).
    """
    return {mode: evaluate_completion([HiddenSequence(sequence, parse_hide_mode(mode), seed)], methods, config,
                                      progress=False).methods
            for mode in hide_modes}


def _add_frame(res: MethodResult, raw: np.ndarray, gt: np.ndarray, pred: np.ndarray, sigma: np.ndarray,
               hole_cause: np.ndarray | None = None, focal: tuple[float, float] | None = None) -> None:
    ssim_values = ssim_map(pred, gt)
    measured = valid_depth(raw)
    regions = {"all": None, "holes": ~measured, "valid": measured}
    if hole_cause is not None:
        beyond_range = np.asarray(hole_cause) == HOLE_RANGE
        regions["range_holes"] = ~measured & beyond_range
        regions["other_holes"] = ~measured & ~beyond_range
    for region, mask in regions.items():
        res.regions[region].update(pred, gt, sigma, region=mask, ssim_values=ssim_values, focal=focal)
    if res.bins:
        with np.errstate(invalid="ignore"):
            for lo, hi, acc in zip(res.depth_bins[:-1], res.depth_bins[1:], res.bins):
                acc.update(pred, gt, sigma, region=~measured & (gt >= lo) & (gt < hi), ssim_values=ssim_values,
                           focal=focal)


def _fmt(value: float, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value * scale:.{digits}f}"


class CompletionEvaluation:
    """Results of :func:`evaluate_completion`: tables, plots and JSON.

    Attributes
    ----------
    methods : dict name -> MethodResult
    sequences : list of str
    n_frames : int
        Frames evaluated (over all sequences).
    config : CompletionEvalConfig
    """

    def __init__(self, methods: dict[str, MethodResult], sequences: list[str], n_frames: int,
                 config: CompletionEvalConfig):
        self.methods = methods
        self.sequences = sequences
        self.n_frames = n_frames
        self.config = config

    def metrics(self, method: str, region: str = "all") -> dict[str, float | int]:
        """Pooled metrics of one method on one region."""
        return self.methods[method].metrics(region)

    def sigma_ratio(self, method: str) -> float:
        """Mean sigma on hole pixels over mean sigma on measured pixels (NaN if undefined)."""
        holes = self.metrics(method, "holes").get("mean_sigma", float("nan"))
        valid = self.metrics(method, "valid").get("mean_sigma", float("nan"))
        return float(holes / valid) if valid and math.isfinite(valid) and valid > 0 else float("nan")

    def to_dict(self) -> dict[str, Any]:
        """Every number, plus the sparsification curves (what ``results.json`` holds)."""
        out: dict[str, Any] = {
            "convention": CONVENTION,
            "regions": {r: REGION_TITLES[r] for r in REGIONS},
            "sequences": self.sequences,
            "n_frames": self.n_frames,
            "config": {"seed": self.config.seed, "max_pixels": self.config.max_pixels,
                       "max_frames": self.config.max_frames, "stride": self.config.stride,
                       "depth_bins": self.config.depth_bins},
            "methods": {},
        }
        for name, res in self.methods.items():
            entry: dict[str, Any] = {
                "ms_per_frame": 1000.0 * res.seconds / res.n_frames if res.n_frames else None,
                "sigma_ratio_holes_to_valid": self.sigma_ratio(name),
            }
            for region in REGIONS:
                entry[region] = self.metrics(name, region)
                sp = res.sparsification(region)
                entry[region]["curves"] = sp.curves() if sp else None
            if res.bins:
                entry["holes_by_depth"] = res.bin_metrics()
            out["methods"][name] = entry
        return out

    def markdown(self) -> str:
        """Markdown tables in the style of the paper's Table I, one per reported region."""
        lines = ["# Depth completion evaluation", ""]
        lines.append(f"{self.n_frames} frames from {len(self.sequences)} sequence(s): "
                     + ", ".join(f"`{s}`" for s in self.sequences))
        lines += ["", f"Convention: {CONVENTION}", ""]
        header = ("| Method | RMSE [m] | MAE [m] | AUSE RMSE | AUSE MAE | AUSE RMSE (random) | SSIM | "
                  "δ1.05 | δ1.10 | δ1.25 | δ1.25² | δ1.25³ | ≤1σ | ≤2σ | ≤3σ | pixels |")
        rule = "|" + "---|" * (header.count("|") - 1)
        for region in TABLE_REGIONS:
            if all(self.metrics(name, region)["n_pixels"] == 0 for name in self.methods):
                continue  # e.g. hole causes on real frames
            lines += [f"## {REGION_TITLES[region]}", "", header, rule]
            for name in self.methods:
                m = self.metrics(name, region)
                cells = [name, _fmt(m["rmse"]), _fmt(m["mae"]), _fmt(m.get("ause_rmse")), _fmt(m.get("ause_mae")),
                         _fmt(m.get("ause_rmse_random")), _fmt(m["ssim"])]
                cells += [_fmt(m[d], 100, 1) for d in DELTA_NAMES]
                cells += [_fmt(m.get(f"calib_{k:g}sigma"), 100, 1) for k in CALIBRATION_KS]
                cells.append(str(m["n_pixels"]))
                lines.append("| " + " | ".join(cells) + " |")
            lines.append("")
        lines += ["## Overshoot: depth beyond the true surface (what a map carves wrongly)", "",
                  f"Share of pixels completed more than {100 * OVERSHOOT_TOLERANCE:g} % beyond the true depth, the "
                  "share still beyond it one sigma nearer (today's free-space-only margin in RC), and the volume "
                  "between the true and the completed surface over the overshooting pixels (m³ per frame).", "",
                  "| Method | region | overshoot % | beyond after -1σ % | m³ per frame |", "|---|---|---|---|---|"]
        for name in self.methods:
            for region in ("range_holes", "other_holes", "holes"):
                m = self.metrics(name, region)
                if m["n_pixels"] == 0 or (region == "holes" and self.metrics(name, "range_holes")["n_pixels"]):
                    continue  # the holes row only where no hole causes split them
                lines.append(f"| {name} | {region.replace('_', ' ')} | {_fmt(m['overshoot'], 100, 1)} | "
                             f"{_fmt(m.get('overshoot_1sigma'), 100, 1)} | {_fmt(m['overshoot_m3_per_frame'])} |")
        lines.append("")
        lines += ["## Uncertainty and speed", "",
                  "| Method | mean σ holes [m] | mean σ measured [m] | ratio | AUSE RMSE / random (all) | ms/frame |",
                  "|---|---|---|---|---|---|"]
        for name, res in self.methods.items():
            h, v, a = self.metrics(name, "holes"), self.metrics(name, "valid"), self.metrics(name, "all")
            rel = (a.get("ause_rmse", float("nan")) / a["ause_rmse_random"]
                   if a.get("ause_rmse_random") else float("nan"))
            ms = 1000.0 * res.seconds / res.n_frames if res.n_frames else float("nan")
            lines.append(f"| {name} | {_fmt(h.get('mean_sigma'))} | {_fmt(v.get('mean_sigma'))} | "
                         f"{_fmt(self.sigma_ratio(name), digits=2)} | {_fmt(rel, digits=2)} | {_fmt(ms, digits=1)} |")
        lines.append("")
        return "\n".join(lines)

    def plot_sparsification(self, method: str, region: str):
        """Figure with the RMSE and MAE sparsification curves (method, oracle, random)."""
        matplotlib.use("Agg", force=False)
        sp = self.methods[method].sparsification(region)
        fig = Figure(figsize=(9, 3.6), dpi=100)
        axes = fig.subplots(1, 2)
        for ax, stat in zip(axes, ("rmse", "mae")):
            if sp is None:
                ax.text(0.5, 0.5, "no pixels / no sigma", ha="center", va="center", transform=ax.transAxes)
                continue
            f = sp.fractions
            ause = getattr(sp, f"ause_{stat}")
            ause_r = getattr(sp, f"ause_{stat}_random")
            ax.plot(f, getattr(sp, f"{stat}_method"), label=f"{method} (AUSE {ause:.3f})", color="C0")
            ax.plot(f, getattr(sp, f"{stat}_oracle"), label="oracle", color="k", linestyle="--")
            ax.plot(f, getattr(sp, f"{stat}_random"), label=f"random (AUSE {ause_r:.3f})", color="C3", alpha=0.7)
            ax.set_xlabel("fraction of pixels removed")
            ax.set_ylabel(f"normalised {stat.upper()}")
            ax.set_xlim(0, 1)
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle(f"Sparsification: {method}, {REGION_TITLES[region].lower()}", fontsize=10)
        fig.tight_layout()
        return fig

    def write(self, out_dir: str | Path, plots: bool = True) -> dict[str, Path]:
        """Write ``results.md``, ``results.json`` and the sparsification plots (atomically).

        Returns
        -------
        dict
            Name -> path of every file written.
        """
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        written = {}
        path = out_dir / "results.json"
        atomic_write_text(path, json.dumps(json_safe(self.to_dict()), indent=2) + "\n")
        written["results.json"] = path
        path = out_dir / "results.md"
        atomic_write_text(path, self.markdown())
        written["results.md"] = path
        if plots:
            for name in self.methods:
                for region in TABLE_REGIONS:
                    fig = self.plot_sparsification(name, region)
                    path = write_figure_png(out_dir / f"sparsification_{_safe_name(name)}_{region}.png", fig)
                    written[path.name] = path
        return written


def _safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def json_safe(value: Any) -> Any:
    """NaN/inf become null (strict JSON), numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
