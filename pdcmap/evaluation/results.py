"""What :func:`~pdcmap.evaluation.protocol.evaluate` and ``discover`` return.

:class:`EvaluationResult` (per strategy :class:`StrategyScores`, the reference map's
:class:`ReferenceScores`, :class:`EvaluationCurves`) and :class:`DiscoverResult` (per
strategy :class:`DiscoveredFreeSpace`, :class:`DiscoverCurves`). ``to_json()`` gives
the content of ``results.json``; indexing a result (``result["strategies"]["RC"]``)
reads that same JSON form. :class:`FrameRecord` is one row of the mapper's per-frame
record (``frames.csv``). Volumes are m^3, distances m.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pdcmap.io_utils import to_plain


@dataclass
class FrameRecord:
    """What :class:`~pdcmap.evaluation.runner.SequenceMapper` records per frame and track (the CSV rows)."""

    frame: int
    timestamp: float
    track: str
    free_m3: float
    occupied_m3: float
    integrate_ms: float


def _without_missing_ratio(scores: Any) -> dict[str, Any]:
    """``scores`` as plain JSON, without ``correct_vs_R`` when there is no R to compare with."""
    out = to_plain(scores)
    if scores.correct_vs_R is None:
        del out["correct_vs_R"]
    return out


@dataclass
class StrategyScores:
    """One strategy's numbers at the end of ``evaluate``.

    Attributes
    ----------
    correct_free_m3, incorrect_free_m3 : float
        Free space that is free (resp. occupied or unknown) in the reference map.
    mesh_accuracy_m : float or None
        Mean distance from the reference map's mesh to this map's mesh.
    mesh_accuracy_eval_to_ref_m : float or None
        The other direction: this map's mesh to the reference mesh.
    scene_mesh_accuracy_m : float or None
        This map's mesh to the true scene mesh (None without one).
    free_m3, occupied_m3 : float
        Free (at the evaluated threshold) and occupied volume of the map.
    mesh_faces : int
    incorrect_share : float or None
        incorrect / correct (None when nothing is correct).
    correct_vs_R : float or None
        correct / correct of ``R``; None (and left out of the JSON) without ``R`` or
        when ``R`` has no correct free space.
    """

    correct_free_m3: float
    incorrect_free_m3: float
    mesh_accuracy_m: float | None
    mesh_accuracy_eval_to_ref_m: float | None
    scene_mesh_accuracy_m: float | None
    free_m3: float
    occupied_m3: float
    mesh_faces: int
    incorrect_share: float | None
    correct_vs_R: float | None = None

    def to_json(self) -> dict[str, Any]:
        return _without_missing_ratio(self)


@dataclass
class ReferenceScores:
    """The reference map (built from ground-truth depth) at the end of ``evaluate``."""

    free_m3: float
    occupied_m3: float
    scene_mesh_accuracy_m: float | None
    mesh_faces: int


@dataclass
class EvaluationCurves:
    """Free space against frame index, measured every ``curve_every`` frames.

    Attributes
    ----------
    frames : list of int
        0-based index of the last frame integrated at each measurement.
    reference_free_m3 : list of float
    correct_free_m3, incorrect_free_m3 : dict of str to list of float
        Per strategy, one value per measurement.
    """

    frames: list[int]
    reference_free_m3: list[float]
    correct_free_m3: dict[str, list[float]]
    incorrect_free_m3: dict[str, list[float]]

    def to_json(self) -> dict[str, Any]:
        return to_plain({
            "frames": self.frames,
            "reference_free_m3": self.reference_free_m3,
            **{name: {"correct_free_m3": values, "incorrect_free_m3": self.incorrect_free_m3[name]}
               for name, values in self.correct_free_m3.items()},
        })


@dataclass
class EvaluationResult:
    """Everything :func:`~pdcmap.evaluation.protocol.evaluate` measured.

    Attributes
    ----------
    strategies : dict of str to StrategyScores
    frames : int
        Frames integrated.
    reference : ReferenceScores
    curves : EvaluationCurves
    sections : dict or None
        The cross-section index (:func:`pdcmap.evaluation.outputs.save_sections`).
    sequence : str
        The sequence's name.
    settings : dict
        Map, evaluation and completion settings, thresholds (JSON values).
    elapsed_s : float
        Mapping time of this run.
    """

    strategies: dict[str, StrategyScores]
    frames: int
    reference: ReferenceScores
    curves: EvaluationCurves
    sections: dict | None
    sequence: str
    settings: dict[str, Any]
    elapsed_s: float

    def to_json(self) -> dict[str, Any]:
        """The content of ``results.json``."""
        return to_plain({
            "strategies": {name: s.to_json() for name, s in self.strategies.items()},
            "frames": self.frames,
            "reference": self.reference,
            "curves": self.curves.to_json(),
            "sections": self.sections,
            "sequence": self.sequence,
            "settings": self.settings,
            "elapsed_s": self.elapsed_s,
        })

    def __getitem__(self, key: str) -> Any:
        """The ``results.json`` entry ``key``."""
        return self.to_json()[key]


@dataclass
class DiscoveredFreeSpace:
    """One strategy's free space discovered by ``discover``.

    Attributes
    ----------
    free_m3_at : dict of str to float
        Free space after ``"25"``, ``"50"``, ``"75"`` and ``"100"`` % of the frames.
    occupied_m3 : float
        Occupied volume at the end.
    ratio_vs_R_at : dict of str to (float or None), or None
        ``free_m3_at`` over ``R``'s (None where ``R`` has none); None (and left out of
        the JSON) when ``R`` is not among the strategies.
    """

    free_m3_at: dict[str, float]
    occupied_m3: float
    ratio_vs_R_at: dict[str, float | None] | None = None

    def to_json(self) -> dict[str, Any]:
        out = to_plain(self)
        if self.ratio_vs_R_at is None:
            del out["ratio_vs_R_at"]
        return out


@dataclass
class DiscoverCurves:
    """Discovered free space per strategy against frame index."""

    frames: list[int]
    free_m3: dict[str, list[float]]

    def to_json(self) -> dict[str, Any]:
        return to_plain({"frames": self.frames, **{name: {"free_m3": v} for name, v in self.free_m3.items()}})


@dataclass
class DiscoverResult:
    """Everything :func:`~pdcmap.evaluation.protocol.discover` measured.

    Attributes
    ----------
    strategies : dict of str to DiscoveredFreeSpace
    frames : int
    frames_at : dict of str to int
        The frame (0-based) after which each percentage of the sequence is integrated.
    curves : DiscoverCurves
    sections : dict or None
    sequence : str
    settings : dict
    elapsed_s : float
    """

    strategies: dict[str, DiscoveredFreeSpace]
    frames: int
    frames_at: dict[str, int]
    curves: DiscoverCurves
    sections: dict | None
    sequence: str
    settings: dict[str, Any]
    elapsed_s: float

    def to_json(self) -> dict[str, Any]:
        """The content of ``results.json``."""
        return to_plain({
            "strategies": {name: s.to_json() for name, s in self.strategies.items()},
            "frames": self.frames,
            "frames_at": self.frames_at,
            "curves": self.curves.to_json(),
            "sections": self.sections,
            "sequence": self.sequence,
            "settings": self.settings,
            "elapsed_s": self.elapsed_s,
        })

    def __getitem__(self, key: str) -> Any:
        """The ``results.json`` entry ``key``."""
        return self.to_json()[key]


# ---------------------------------------------------------------------------- evaluate-real

@dataclass
class HiddenDepthScores:
    """One completion method's scores on the hidden pixels of one hide mode (``evaluate-real``).

    Errors are completed minus hidden raw depth (m), pooled over the scored frames;
    a pixel the method left empty counts as depth 0 (see :mod:`pdcmap.completion.metrics`).

    Attributes
    ----------
    hole_rmse_m, hole_mae_m : float or None
    delta_1_25 : float or None
        Share with max(p/g, g/p) < 1.25.
    within_1sigma, within_2sigma, within_3sigma : float or None
        Share with |error| <= k sigma.
    ause_rmse, ause_rmse_random, ause_mae : float or None
        AUSE of the method's sigma order, and of a random order (no information).
    mean_sigma_m, median_error_m : float or None
        Mean predicted sigma; median signed error (> 0: completed too far).
    coverage : float or None
        Share of hidden pixels the method filled.
    n_pixels, n_frames : int
    measured_rmse_m : float or None
        RMSE on the pixels the method was given (its change to the input).
    ms_per_frame : float or None
    by_depth : list of dict
        Per bin of the true depth: ``depth_m`` [lo, hi], ``n_pixels``, ``rmse_m``,
        ``mae_m``, ``delta_1_25``, ``within_1sigma``, ``within_2sigma``.
    histogram : dict
        :func:`pdcmap.completion.metrics.error_histogram` of the errors.
    reliability : dict
        ``nominal`` and ``observed`` coverages
        (:func:`pdcmap.completion.metrics.reliability_curve`).
    """

    hole_rmse_m: float | None
    hole_mae_m: float | None
    delta_1_25: float | None
    within_1sigma: float | None
    within_2sigma: float | None
    within_3sigma: float | None
    ause_rmse: float | None
    ause_rmse_random: float | None
    ause_mae: float | None
    mean_sigma_m: float | None
    median_error_m: float | None
    coverage: float | None
    n_pixels: int
    n_frames: int
    measured_rmse_m: float | None
    ms_per_frame: float | None
    by_depth: list[dict[str, Any]]
    histogram: dict[str, Any]
    reliability: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return to_plain(self)


@dataclass
class RealStrategyScores:
    """One strategy's map from the hidden frames against the reference from the full raw depth.

    Attributes
    ----------
    correct_free_m3 : float
        Free in this map (p < 0.04 %) and in the reference (p < 3 %).
    incorrect_free_m3 : float
        Free in this map where the reference observed space that is not free (occupied,
        or observed but not below its threshold): the reference contradicts it.
    incorrect_occupied_m3 : float
        The part of ``incorrect_free_m3`` where the reference is occupied (o > 0).
    free_outside_reference_m3 : float
        Free in this map where the reference never looked: neither right nor wrong
        (through a wall, or into the reference's own holes).
    free_m3 : float
        All free space of this map (the sum of the three above).
    occupied_m3 : float
    incorrect_share : float or None
        incorrect / correct.
    correct_vs_R : float or None
        correct / correct of ``R`` (None without ``R``; left out of the JSON then).
    mesh_accuracy_m, mesh_accuracy_eval_to_ref_m : float or None
        Reference mesh -> this mesh, and this mesh -> the reference mesh (m).
    mesh_faces : int
    """

    correct_free_m3: float
    incorrect_free_m3: float
    incorrect_occupied_m3: float
    free_outside_reference_m3: float
    free_m3: float
    occupied_m3: float
    incorrect_share: float | None
    mesh_accuracy_m: float | None
    mesh_accuracy_eval_to_ref_m: float | None
    mesh_faces: int
    correct_vs_R: float | None = None

    def to_json(self) -> dict[str, Any]:
        return _without_missing_ratio(self)


@dataclass
class RealReferenceScores:
    """The reference map from the full raw depth of every frame."""

    free_m3: float
    observed_m3: float
    occupied_m3: float
    mesh_faces: int


@dataclass
class HideModeResult:
    """Everything ``evaluate-real`` measured under one hide mode.

    Attributes
    ----------
    mode : dict
        ``name``, ``kind``, ``range_m`` and ``range_holes`` (whether it hides range
        holes or other holes).
    hidden : dict
        Over the scored frames: ``frames``, ``measured_pixels``, ``hidden_pixels``,
        ``hidden_share`` (of the measured pixels).
    completion : dict of str to HiddenDepthScores
        Per completion method.
    strategies : dict of str to RealStrategyScores, or None
        Per strategy, when this mode was mapped.
    reference : RealReferenceScores or None
    map_dir : str or None
        The ``evaluate`` run on the hidden sequence (relative to the output folder).
    sections : dict or None
        Its cross-section index (paths relative to ``map_dir``).
    """

    mode: dict[str, Any]
    hidden: dict[str, Any]
    completion: dict[str, HiddenDepthScores]
    strategies: dict[str, RealStrategyScores] | None = None
    reference: RealReferenceScores | None = None
    map_dir: str | None = None
    sections: dict | None = None

    def to_json(self) -> dict[str, Any]:
        return to_plain({
            "mode": self.mode, "hidden": self.hidden,
            "completion": {name: s.to_json() for name, s in self.completion.items()},
            "strategies": None if self.strategies is None else {n: s.to_json() for n, s in self.strategies.items()},
            "reference": self.reference, "map_dir": self.map_dir, "sections": self.sections,
        })


@dataclass
class RealEvaluationResult:
    """Everything :func:`~pdcmap.evaluation.real.evaluate_real` measured.

    ``completion``, ``strategies`` and ``reference`` of the JSON are those of the
    primary mode (the first given) and of the primary map mode (the first mapped);
    ``modes`` holds every mode.

    Attributes
    ----------
    modes : dict of str to HideModeResult
    primary_mode : str
    map_mode : str or None
    frames : int
    sequence : str
    definitions : dict of str to str
        What each number means (also in the report).
    settings : dict
    elapsed_s : float
    """

    modes: dict[str, HideModeResult]
    primary_mode: str
    map_mode: str | None
    frames: int
    sequence: str
    definitions: dict[str, str]
    settings: dict[str, Any]
    elapsed_s: float

    def to_json(self) -> dict[str, Any]:
        """The content of ``results.json``."""
        primary = self.modes[self.primary_mode].to_json()
        mapped = self.modes[self.map_mode].to_json() if self.map_mode is not None else {}
        return to_plain({
            "protocol": "evaluate-real",
            "sequence": self.sequence,
            "frames": self.frames,
            "mode": self.primary_mode,
            "completion": primary["completion"],
            "map_mode": self.map_mode,
            "strategies": mapped.get("strategies") or {},
            "reference": mapped.get("reference"),
            "modes": {name: m.to_json() for name, m in self.modes.items()},
            "definitions": self.definitions,
            "settings": self.settings,
            "elapsed_s": self.elapsed_s,
        })

    def __getitem__(self, key: str) -> Any:
        """The ``results.json`` entry ``key``."""
        return self.to_json()[key]
