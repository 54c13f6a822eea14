"""Where the shipped model files lie, in a module that imports no torch: the mapping
commands look the beyond-range classifier up (its SHA-256, against what a completion
folder stores) without building a network (:mod:`pdcmap.completion.sources`)."""

from __future__ import annotations

from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
#: The shipped model's beyond-range classifier (:mod:`pdcmap.completion.beyond_range`).
DEFAULT_BEYOND_RANGE = MODELS_DIR / "default.range.pt"


def beyond_range_file(path: str | Path) -> Path:
    """The classifier file a name stands for: ``"default"`` is :data:`DEFAULT_BEYOND_RANGE`."""
    return DEFAULT_BEYOND_RANGE if str(path).strip().lower() == "default" else Path(path)
