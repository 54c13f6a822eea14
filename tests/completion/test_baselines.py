"""Classical baselines: they fill holes well on simple geometry, with a sensible sigma."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion import metrics as M
from pdcmap.completion.baselines import BASELINES, HeuristicSigma, IPBasic, IPBasicConfig, get_baseline


def _plane_and_box(h: int = 120, w: int = 160, seed: int = 0, box: bool = True):
    """A slanted wall (with a box in front), plus round holes in the raw depth."""
    v, u = np.mgrid[0:h, 0:w]
    gt = (2.0 + 0.008 * v + 0.004 * u).astype(np.float32)
    if box:
        gt[(u > 50) & (u < 90) & (v > 30) & (v < 75)] = 1.2
    rng = np.random.default_rng(seed)
    raw = gt + rng.normal(0, 0.002, gt.shape).astype(np.float32)
    holes = np.zeros(gt.shape, bool)
    for _ in range(8):
        cy, cx, r = rng.integers(0, h), rng.integers(0, w), rng.integers(4, 12)
        holes |= (v - cy) ** 2 + (u - cx) ** 2 < r * r
    raw[holes] = 0.0
    raw[0:3, 0:3] = np.nan  # NaN also means no measurement
    holes[0:3, 0:3] = True
    return np.full((h, w, 3), 100, np.uint8), raw, gt, holes


@pytest.mark.parametrize("name", sorted(BASELINES))
@pytest.mark.parametrize("box", [False, True])
def test_baseline_fills_holes_far_better_than_a_naive_fill(name, box):
    rgb, raw, gt, holes = _plane_and_box(box=box)
    method = get_baseline(name)
    depth, sigma = method.complete(rgb, raw)
    assert depth.dtype == np.float32 and sigma.dtype == np.float32
    assert depth.shape == raw.shape and sigma.shape == raw.shape
    assert np.all(np.isfinite(depth) & (depth > 0)), "every pixel is filled"
    assert np.all(np.isfinite(sigma) & (sigma > 0))
    valid = ~holes
    np.testing.assert_array_equal(depth[valid], raw[valid])  # raw measurements are kept
    naive = np.where(valid, raw, np.nanmean(np.where(valid, raw, np.nan)))
    naive_rmse = M.rmse(naive, gt, holes)
    # Holes across the box's outline are ambiguous (which surface continues?), so the
    # bar is lower with the box than on the plane alone.
    assert M.rmse(depth, gt, holes) < (0.5 if box else 0.2) * naive_rmse
    # Larger sigma where the error is larger: ordering by sigma beats a random order.
    acc = M.CompletionMetrics()
    acc.update(depth, gt, sigma)
    r = acc.result()
    assert r["ause_rmse"] < 0.5 * r["ause_rmse_random"]
    assert sigma[holes].mean() > sigma[valid].mean()


def test_sigma_grows_away_from_valid_pixels():
    h, w = 60, 80
    raw = np.full((h, w), 3.0, np.float32)
    raw[10:50, 10:70] = 0.0  # one big rectangular hole on a fronto-parallel wall
    for name in BASELINES:
        depth, sigma = get_baseline(name).complete(None, raw)
        np.testing.assert_allclose(depth, 3.0, atol=1e-3)
        row = sigma[30, 5:40]  # from valid pixels into the middle of the hole
        assert np.all(np.diff(row) >= -1e-3), name  # (Telea wiggles by a quantisation step)
        # 20 px at 3 m with f = 65.6 px is a 0.9 m lateral gap: 0.27 m of sigma at 0.3 m/m.
        assert row[-1] > row[0] + 0.2


def test_heuristic_sigma_terms():
    z = np.full((9, 9), 2.0, np.float32)
    valid = np.ones_like(z, bool)
    s = HeuristicSigma(base=0.01, k_depth=0.0025, k_distance=0.0, k_edge=0.0)(z, valid, np.zeros_like(z))
    np.testing.assert_allclose(s, 0.01 + 0.0025 * 4.0, rtol=1e-6)
    z[4:, :] = 3.0  # a depth edge: sigma rises next to it
    s = HeuristicSigma(base=0.01, k_depth=0.0, k_distance=0.0, k_edge=0.5)(z, valid, np.zeros_like(z))
    assert s[4, 4] == pytest.approx(0.51) and s[0, 4] == pytest.approx(0.01)


def test_ipbasic_prefers_the_nearer_surface_at_a_gap():
    raw = np.zeros((40, 40), np.float32)
    raw[:, :20] = 1.0
    raw[:, 22:] = 4.0  # a 2-pixel gap between a near and a far surface
    depth, _ = IPBasic(IPBasicConfig(median_size=0, blur="none")).complete(None, raw)
    np.testing.assert_allclose(depth[:, 20:22], 1.0)


def test_empty_input_and_bad_shapes():
    depth, sigma = get_baseline("ipbasic").complete(None, np.zeros((8, 8), np.float32))
    assert np.all(depth == 0) and np.all(np.isinf(sigma))
    with pytest.raises(ValueError, match="depth"):
        get_baseline("telea").complete(None, np.zeros((8, 8, 2)))
    with pytest.raises(ValueError, match="rgb"):
        get_baseline("telea").complete(np.zeros((4, 8, 3), np.uint8), np.ones((8, 8)))
    with pytest.raises(ValueError, match="known: ipbasic, nearest, telea"):
        get_baseline("bilinear")
    with pytest.raises(ValueError, match="blur"):
        IPBasicConfig(blur="box")


def test_complete_batch_matches_single_calls():
    _, raw, _, _ = _plane_and_box(60, 80)
    method = get_baseline("ipbasic")
    out = method.complete_batch([None, None], [raw, raw[::-1].copy()])
    np.testing.assert_array_equal(out[0][0], method.complete(None, raw)[0])
    np.testing.assert_array_equal(out[1][1], method.complete(None, raw[::-1].copy())[1])


def test_nearest_fill_copies_the_nearest_measurement():
    raw = np.zeros((5, 9), np.float32)
    raw[:, 0] = 1.0  # left column measured at 1 m
    raw[:, 8] = 3.0  # right column at 3 m
    depth, sigma = get_baseline("nearest").complete(None, raw)
    np.testing.assert_array_equal(depth[:, :4], 1.0)  # columns 1-3 are nearer the left
    np.testing.assert_array_equal(depth[:, 5:], 3.0)
    assert set(np.unique(depth[:, 4])) <= {1.0, 3.0}  # the middle column is a tie
    # Its sigma grows with the gap to the measurement, as the other baselines' does.
    assert sigma[2, 3] > sigma[2, 1] > sigma[2, 0]
