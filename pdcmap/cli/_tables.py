"""Result tables printed by ``pdcmap evaluate``, ``discover``, ``evaluate-real`` and ``demo``."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the library is imported where it is used (see pdcmap.cli)
    from pdcmap.evaluation.results import DiscoverResult, EvaluationResult, RealEvaluationResult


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


def print_real_tables(results: RealEvaluationResult) -> None:
    """Per hide mode: completion scores on the hidden pixels and the map table."""
    def pct(v: float | None) -> str:
        return "n/a" if v is None else f"{100 * v:.1f}"

    for name, mode in results.modes.items():
        h = mode.hidden
        print(f"\n{name}: {h['hidden_pixels']} hidden pixels ({100 * h['hidden_share']:.1f} % of the measured) "
              f"in {h['frames']} frames")
        if mode.completion:
            print(f"  {'method':<10}{'RMSE m':>9}{'MAE m':>9}{'d<1.25 %':>10}{'<=1s %':>8}{'<=2s %':>8}"
                  f"{'AUSE':>8}{'AUSE rnd':>10}")
            for m, c in mode.completion.items():
                print(f"  {m:<10}{_number(c.hole_rmse_m):>9}{_number(c.hole_mae_m):>9}{pct(c.delta_1_25):>10}"
                      f"{pct(c.within_1sigma):>8}{pct(c.within_2sigma):>8}{_number(c.ause_rmse):>8}"
                      f"{_number(c.ause_rmse_random):>10}")
        if mode.strategies:
            print(f"  {'strategy':<14}{'correct m3':>12}{'incorrect m3':>14}{'(occupied)':>12}{'outside ref m3':>16}"
                  f"{'mesh acc m':>12}")
            for s, e in mode.strategies.items():
                print(f"  {s:<14}{_number(e.correct_free_m3, 2):>12}{_number(e.incorrect_free_m3):>14}"
                      f"{_number(e.incorrect_occupied_m3):>12}{_number(e.free_outside_reference_m3):>16}"
                      f"{_number(e.mesh_accuracy_m):>12}")
            print(f"  reference: {mode.reference.free_m3:.2f} m3 free, {mode.reference.observed_m3:.2f} m3 observed")
