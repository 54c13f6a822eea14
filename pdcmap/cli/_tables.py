"""Result tables printed by ``pdcmap evaluate``, ``discover`` and ``demo``."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the library is imported where it is used (see pdcmap.cli)
    from pdcmap.evaluation.results import DiscoverResult, EvaluationResult


def _number(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def print_evaluation_table(results: EvaluationResult) -> None:
    """Correct and incorrect free space (m^3) and mesh accuracies (m) per strategy."""
    print(f"{'strategy':<14}{'correct m3':>12}{'incorrect m3':>14}{'mesh acc m':>12}{'scene acc m':>13}")
    for name, e in results.strategies.items():
        print(f"{name:<14}{_number(e.correct_free_m3, 2):>12}{_number(e.incorrect_free_m3):>14}"
              f"{_number(e.mesh_accuracy_m):>12}{_number(e.scene_mesh_accuracy_m):>13}")


def print_claims(results: EvaluationResult) -> None:
    """The paper's claims, PASS or FAIL, with the measured values."""
    from pdcmap.evaluation.report import check_claims

    for c in check_claims(results):
        print(f"  {'PASS' if c['passed'] else 'FAIL'}: {c['claim']} ({c['value']})")


def print_discover_table(results: DiscoverResult) -> None:
    """Free space (m^3) per strategy after 25/50/75/100 % of the sequence."""
    percents = list(results.frames_at)
    print(f"{'strategy':<14}" + "".join(f"{p + ' %':>12}" for p in percents) + "   (free m^3)")
    for name, e in results.strategies.items():
        print(f"{name:<14}" + "".join(f"{e.free_m3_at[p]:>12.2f}" for p in percents))
