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
        out = to_plain(self)
        if self.correct_vs_R is None:
            del out["correct_vs_R"]
        return out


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
