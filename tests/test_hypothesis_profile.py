"""Property tests are reproducible: the suite's hypothesis profile is derandomized."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st


def test_profile_is_derandomized_without_a_database():
    assert settings.default.derandomize
    assert settings.default.database is None
    # Settings objects made by test modules inherit it (as tests/mapping/test_properties.py's do).
    assert settings(max_examples=5, deadline=None).derandomize


def test_two_runs_draw_the_same_examples():
    def draws() -> list[tuple[float, int]]:
        seen: list[tuple[float, int]] = []

        @settings(max_examples=15, deadline=None)
        @given(st.floats(-1e3, 1e3), st.integers(0, 10**9))
        def record(x, k):
            seen.append((x, k))

        record()
        return seen

    first, second = draws(), draws()
    assert len(first) >= 10
    assert first == second
    assert len(set(first)) > 5  # real draws, not one repeated example
