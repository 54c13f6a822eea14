"""Shared fixtures: tiny scenes built in memory, and the path of the shared real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pdcmap.data.frame import Frame, Intrinsics

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
TEDDY = SHARED_DATA / "real" / "rgbd_dataset_freiburg3_teddy"


@pytest.fixture
def teddy_path() -> Path:
    """The TUM fr3/teddy sample; tests using it skip when ../shared is absent."""
    if not TEDDY.is_dir():
        pytest.skip(f"real data not found at {TEDDY} (a user's clone has no ../shared)")
    return TEDDY


@pytest.fixture
def small_intrinsics() -> Intrinsics:
    """A 64x48 pinhole camera with a ~60 degree horizontal field of view."""
    return Intrinsics(fx=55.0, fy=55.0, cx=31.5, cy=23.5, width=64, height=48)


@pytest.fixture
def wall_frame(small_intrinsics: Intrinsics) -> Frame:
    """A camera at the origin looking down +z at a flat wall 2 m away."""
    h, w = small_intrinsics.shape
    depth = np.full((h, w), 2.0, dtype=np.float32)
    rgb = np.full((h, w, 3), 128, dtype=np.uint8)
    return Frame(rgb=rgb, depth=depth, T_WC=np.eye(4), timestamp=0.0, intrinsics=small_intrinsics,
                 depth_gt=depth.copy())
