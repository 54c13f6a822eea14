"""Hiding measured depth: each mode hides what it says, only measured pixels, reproducibly."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.data.degrade import incidence_angle
from pdcmap.data.frame import Frame, InMemorySequence, Intrinsics
from pdcmap.data.hide import (
    HIDE_KINDS,
    HiddenSequence,
    HideConfig,
    HideMode,
    depth_discontinuities,
    depth_normals,
    donor_index,
    parse_hide_mode,
)
from pdcmap.errors import ConfigError, DataError

INTR = Intrinsics(fx=60.0, fy=60.0, cx=39.5, cy=29.5, width=80, height=60)


def _frames(n: int = 6, seed: int = 0) -> list[Frame]:
    """A wall receding to the right (1.2 .. 7 m, seen at 50-80 deg) with a box at 1 m
    in front, random holes."""
    rng = np.random.default_rng(seed)
    h, w = INTR.shape
    v, u = np.mgrid[0:h, 0:w]
    frames = []
    for k in range(n):
        depth = (1.2 * np.exp(1.8 * u / w)).astype(np.float32)
        depth[(np.abs(u - 30 - k) < 8) & (np.abs(v - 30) < 8)] = 1.0
        holes = np.zeros((h, w), bool)
        for _ in range(3):
            cy, cx, r = rng.integers(0, h), rng.integers(0, w), rng.integers(3, 8)
            holes |= (v - cy) ** 2 + (u - cx) ** 2 < r * r
        depth[holes] = 0.0
        depth[0, 0] = np.nan  # NaN is no measurement too
        T = np.eye(4)
        T[0, 3] = 0.1 * k
        frames.append(Frame(rgb=np.full((h, w, 3), 90, np.uint8), depth=depth, T_WC=T, timestamp=float(k),
                            intrinsics=INTR, depth_gt=np.full((h, w), 7.0, np.float32), index=k))
    return frames


@pytest.fixture
def sequence():
    return InMemorySequence(_frames(), name="wall")


def _measured(d):
    return np.isfinite(d) & (d > 0)


ALL_MODES = [HideMode("range", 3.0), *(HideMode(k) for k in HIDE_KINDS if k != "range")]


@pytest.mark.parametrize("mode", ALL_MODES, ids=lambda m: m.name)
def test_every_mode_hides_measured_pixels_only_and_keeps_the_rest(sequence, mode):
    hidden_seq = HiddenSequence(sequence, mode, seed=3)
    total = 0
    for i in range(len(sequence)):
        raw = sequence[i].depth
        frame = hidden_seq[i]
        hidden = frame.extras["hidden"]
        assert hidden.dtype == bool and hidden.shape == raw.shape
        assert not np.any(hidden & ~_measured(raw)), "only measured pixels can be hidden"
        np.testing.assert_array_equal(frame.depth[hidden], 0.0)  # the hidden depth is gone ...
        kept = ~hidden & _measured(raw)
        np.testing.assert_array_equal(frame.depth[kept], raw[kept])  # ... the rest untouched
        assert not np.any(_measured(frame.depth) & ~_measured(raw))
        # The "ground truth" is the full raw depth, not the sequence's own depth_gt.
        np.testing.assert_array_equal(frame.depth_gt, np.where(_measured(raw), raw, 0.0))
        np.testing.assert_array_equal(frame.rgb, sequence[i].rgb)
        np.testing.assert_array_equal(frame.T_WC, sequence[i].T_WC)
        total += int(hidden.sum())
    assert total > 0, f"{mode.name} hid nothing"


@pytest.mark.parametrize("mode", ALL_MODES, ids=lambda m: m.name)
def test_masks_are_reproducible_from_the_seed_in_any_order(sequence, mode):
    a = HiddenSequence(sequence, mode, seed=11)
    b = HiddenSequence(InMemorySequence(_frames(), name="wall"), mode, seed=11)
    forward = [a.hidden_mask(i) for i in range(len(sequence))]
    backward = [b.hidden_mask(i) for i in reversed(range(len(sequence)))][::-1]
    for x, y in zip(forward, backward):
        np.testing.assert_array_equal(x, y)
    if mode.kind in ("transplant", "blobs", "edges", "grazing"):  # the random modes depend on the seed
        other = HiddenSequence(sequence, mode, seed=12)
        assert any(not np.array_equal(m, other.hidden_mask(i)) for i, m in enumerate(forward))


def test_range_cut_hides_exactly_the_far_measurements(sequence):
    for cut in (2.0, 3.5):
        seq = HiddenSequence(sequence, HideMode("range", cut))
        for i in range(len(sequence)):
            raw = sequence[i].depth
            with np.errstate(invalid="ignore"):
                np.testing.assert_array_equal(seq.hidden_mask(i), _measured(raw) & (raw > cut))


def test_transplant_lays_a_far_frame_s_holes_on_measured_pixels(sequence):
    seq = HiddenSequence(sequence, HideMode("transplant"), seed=5, config=HideConfig(transplant_min_gap=3))
    for i in range(len(sequence)):
        j = seq.donor(i)
        assert abs(i - j) >= 3
        raw, donor = sequence[i].depth, sequence[j].depth
        np.testing.assert_array_equal(seq.hidden_mask(i), _measured(raw) & ~_measured(donor))
    # The default gap is a quarter of the sequence; a one-frame sequence has no donor.
    rng = np.random.default_rng(0)
    assert all(abs(donor_index(40, 20, rng) - 20) >= 10 for _ in range(50))
    with pytest.raises(DataError, match="at least two frames"):
        HiddenSequence(InMemorySequence(_frames(1)), HideMode("transplant"))


def test_edges_hide_bands_at_depth_jumps_only(sequence):
    raw = sequence[0].depth
    jumps = depth_discontinuities(raw, 0.05)
    assert jumps.any()
    seq = HiddenSequence(sequence, HideMode("edges"), config=HideConfig(edge_band_px=8, edge_dropout=1.0))
    hidden = seq.hidden_mask(0)
    # Band half-width 8 px at 640 wide = 1 px at 80 wide: within one pixel of a jump.
    from scipy.ndimage import binary_dilation

    near = binary_dilation(jumps, np.ones((3, 3), bool))
    assert hidden.any() and not np.any(hidden & ~near)
    np.testing.assert_array_equal(hidden, near & _measured(raw))


def test_blobs_cover_about_their_rate():
    frames = [Frame(rgb=np.zeros((240, 320, 3), np.uint8), depth=np.full((240, 320), 2.0, np.float32),
                    T_WC=np.eye(4), timestamp=float(k), intrinsics=INTR.scaled(320, 240)) for k in range(4)]
    seq = HiddenSequence(InMemorySequence(frames), HideMode("blobs"), config=HideConfig(blob_rate=0.2))
    share = np.mean([seq.hidden_mask(i).mean() for i in range(4)])
    assert share == pytest.approx(0.2, abs=0.05)


def _plane_depth(intr: Intrinsics, tilt_deg: float) -> np.ndarray:
    """z-depth of a plane through (0, 0, 2) turned by ``tilt_deg`` about the camera's y axis."""
    h, w = intr.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x = (u - intr.cx) / intr.fx
    n = np.array([np.sin(np.deg2rad(tilt_deg)), 0.0, -np.cos(np.deg2rad(tilt_deg))])
    t = (n[2] * 2.0) / (n[0] * x + n[2])  # z of the ray (x, y, 1) t on the plane n.p = n.(0,0,2)
    return np.where(t > 0, t, 0.0).astype(np.float32)


def test_grazing_hides_steep_surfaces_not_frontal_ones():
    intr = INTR.scaled(160, 120)
    frontal = _plane_depth(intr, 10.0)
    steep = _plane_depth(intr, 80.0)
    normals, ok = depth_normals(steep, intr, 7)
    # The estimated incidence angle is the plane's (where the plane is in view and
    # away from the jump to infinity on the right).
    h, w = intr.shape
    x = (np.arange(w) - intr.cx) / intr.fx
    n = np.array([np.sin(np.deg2rad(80.0)), 0.0, -np.cos(np.deg2rad(80.0))])
    y = (np.arange(h) - intr.cy) / intr.fy
    true = np.degrees(np.arccos(np.abs(x * n[0] + n[2]) / np.sqrt(1 + x**2 + y[:, None] ** 2)))
    assert ok.mean() > 0.35
    assert np.abs(np.degrees(incidence_angle(normals, intr)) - true)[ok].max() < 2.0
    frames = [Frame(rgb=np.zeros((120, 160, 3), np.uint8), depth=d, T_WC=np.eye(4), timestamp=float(k),
                    intrinsics=intr) for k, d in enumerate((frontal, steep))]
    seq = HiddenSequence(InMemorySequence(frames), HideMode("grazing"))
    assert seq.hidden_mask(0).mean() == 0.0
    # Incidence = tilt +- the ray's own angle (up to 53 deg here): beyond 70 deg on the
    # left part of the steep plane.
    assert seq.hidden_mask(1).mean() > 0.1


def test_hide_modes_parse_and_refuse_nonsense():
    assert parse_hide_mode("range:2.5").name == "range2.5m"
    assert parse_hide_mode("range2m") == HideMode("range", 2.0)
    assert parse_hide_mode(" Transplant ").name == "transplant"
    assert HideMode("range", 3.0).is_range and not HideMode("edges").is_range
    for bad in ("range:", "range:-1", "range:x", "shadow"):
        with pytest.raises(ConfigError):
            parse_hide_mode(bad)
    with pytest.raises(ConfigError, match="takes no distance"):
        HideMode("blobs", 2.0)
    with pytest.raises(ConfigError):
        HideConfig(blob_rate=0.0)


def test_truth_target_keeps_the_synthetic_ground_truth(sequence):
    """``target="truth"`` hides the same pixels but scores them against the frame's own
    ground truth (training data), and refuses frames without one."""
    raw = HiddenSequence(sequence, HideMode("range", 3.0), seed=0)
    truth = HiddenSequence(sequence, HideMode("range", 3.0), seed=0, target="truth")
    a, b = raw[2], truth[2]
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(b.depth_gt, sequence[2].depth_gt)  # 7 m everywhere, not the raw depth
    assert not np.array_equal(a.depth_gt, b.depth_gt)
    assert b.extras["hidden"].any() and b.hole_cause is None
    no_gt = InMemorySequence([f.__class__(**{**f.__dict__, "depth_gt": None}) for f in _frames(3)], name="raw")
    with pytest.raises(DataError, match="no ground-truth depth"):
        HiddenSequence(no_gt, HideMode("range", 3.0), target="truth")[0]
    with pytest.raises(ConfigError, match="target"):
        HiddenSequence(sequence, HideMode("range", 3.0), target="gt")
