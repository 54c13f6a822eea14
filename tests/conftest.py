"""Shared fixtures: tiny scenes built in memory, and the path of the shared real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from pdcmap.data.frame import Frame, Intrinsics

import os
import resource

# A guard against runaway allocations: on this 2-core, 24 GiB machine a test that needs
# more than a few GiB is a bug, and hitting the limit raises MemoryError in that test
# instead of swapping the whole machine to a halt.
_LIMIT_GB = float(os.environ.get("PDCMAP_TEST_MEMORY_LIMIT_GB", "12"))
if _LIMIT_GB > 0:
    _soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    _want = int(_LIMIT_GB * 2**30)
    if _hard == resource.RLIM_INFINITY or _hard > _want:
        resource.setrlimit(resource.RLIMIT_AS, (_want, _hard))

# Property tests are reproducible: every run draws the same examples (seeded by a hash of
# each test function; no example database). `--hypothesis-profile=default` draws at random.
settings.register_profile("pdcmap", derandomize=True, database=None)
settings.load_profile("pdcmap")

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


def make_holey_sequence(n_frames: int = 4, intrinsics: Intrinsics | None = None, seed: int = 0):
    """Frames of a slanted wall with a box in front, raw depth with holes, and depth_gt.

    Returns an ``InMemorySequence`` (for completion tests: ground truth everywhere,
    about 15 % of the raw depth missing in round holes and a band at the box's edge).
    """
    from pdcmap.data.frame import InMemorySequence

    intr = intrinsics or Intrinsics(fx=55.0, fy=55.0, cx=31.5, cy=23.5, width=64, height=48)
    h, w = intr.shape
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:h, 0:w]
    frames = []
    for k in range(n_frames):
        gt = (2.0 + 0.01 * v + 0.005 * (u + 2 * k)).astype(np.float32)
        box = (np.abs(u - 25 - 2 * k) < 9) & (np.abs(v - 22) < 8)
        gt[box] = 1.3
        raw = gt + rng.normal(0, 0.003, gt.shape).astype(np.float32)
        holes = np.zeros((h, w), bool)
        for _ in range(4):
            cy, cx, r = rng.integers(0, h), rng.integers(0, w), rng.integers(3, 7)
            holes |= (v - cy) ** 2 + (u - cx) ** 2 < r * r
        holes |= np.abs(u - 25 - 2 * k - 9) <= 1  # a band at the box's right edge
        raw[holes] = 0.0
        rgb = np.stack([(gt * 60).astype(np.uint8)] * 3, axis=-1)
        T = np.eye(4)
        T[0, 3] = 0.05 * k
        frames.append(Frame(rgb=rgb, depth=raw, T_WC=T, timestamp=10.0 + 0.1 * k, intrinsics=intr,
                            depth_gt=gt, index=k))
    return InMemorySequence(frames, name="holey")


@pytest.fixture
def holey_sequence():
    """A 4-frame in-memory sequence with holes in raw depth and full ground truth."""
    return make_holey_sequence()


@pytest.fixture
def holey_layout(tmp_path, holey_sequence) -> Path:
    """:func:`make_holey_sequence` written as a pdcmap layout folder (depth scale 2000)."""
    from pdcmap.data.layout import write_layout

    path = tmp_path / "holey"
    write_layout(path, holey_sequence, holey_sequence.intrinsics, depth_scale=2000.0)
    return path
