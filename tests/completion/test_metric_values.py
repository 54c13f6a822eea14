"""Completion metrics against values worked out by hand (and SSIM against scikit-image).

Every expected number below is derived in the comments from the metric's definition
(pdcmap/completion/metrics.py, DESIGN.md §2.4), not taken from a run of the code, so a
wrong factor, a wrong normalisation or a reversed order fails.
"""

from __future__ import annotations

import numpy as np
import pytest
from skimage.metrics import structural_similarity

from pdcmap.completion import metrics as M

# --- sparsification and AUSE --------------------------------------------------------
#
# Four pixels, signed errors e and predicted sigmas s:
#
#   pixel   e      |e|   e^2    s
#   p0     +0.1    0.1   0.01   0.3
#   p1     -0.4    0.4   0.16   0.1
#   p2     +0.2    0.2   0.04   0.2
#   p3     +0.8    0.8   0.64   0.5
#
# The method removes the largest sigma first: p3, p0, p2 (p1 stays last).
# The oracle removes the largest |e| first:  p3, p1, p2 (p0 stays last).
#
# RMSE of the kept pixels (mean of e^2, square-rooted), all four: sqrt(0.85 / 4) = sqrt(0.2125).
#   kept   method                      oracle
#   4      0.2125                      0.2125
#   3      (0.01+0.16+0.04)/3 = 0.07   0.07            (both removed p3)
#   2      (0.16+0.04)/2     = 0.10    (0.01+0.04)/2 = 0.025
#   1      0.16                        0.01
# Each curve is divided by its value at f = 0, sqrt(0.2125). The differences
# (method - oracle) at kept = 4, 3, 2, 1 are 0, 0, D2, D1 with
#   D2 = (sqrt(0.10) - sqrt(0.025)) / sqrt(0.2125),   D1 = (0.4 - 0.1) / sqrt(0.2125).
#
# MAE of the kept pixels, all four: 1.5 / 4 = 0.375.
#   kept   method              oracle
#   3      0.7 / 3             0.7 / 3
#   2      (0.4+0.2)/2 = 0.3   (0.1+0.2)/2 = 0.15
#   1      0.4                 0.1
# Normalised differences: 0, 0, 0.15 / 0.375 = 0.4, 0.3 / 0.375 = 0.8.
E4 = np.array([0.1, -0.4, 0.2, 0.8])
S4 = np.array([0.3, 0.1, 0.2, 0.5])
RMSE_ALL = np.sqrt(0.2125)
D2 = (np.sqrt(0.10) - np.sqrt(0.025)) / RMSE_ALL
D1 = (0.4 - 0.1) / RMSE_ALL


def test_sparsification_curves_by_hand_at_quarters():
    quarters = np.array([0.0, 0.25, 0.5, 0.75])  # remove 0, 1, 2, 3 of the 4 pixels
    sp = M.sparsification(E4, S4, quarters)
    np.testing.assert_allclose(sp.rmse_method, np.sqrt([0.2125, 0.07, 0.10, 0.16]) / RMSE_ALL, rtol=1e-12)
    np.testing.assert_allclose(sp.rmse_oracle, np.sqrt([0.2125, 0.07, 0.025, 0.01]) / RMSE_ALL, rtol=1e-12)
    np.testing.assert_allclose(sp.mae_method, np.array([0.375, 0.7 / 3, 0.3, 0.4]) / 0.375, rtol=1e-12)
    np.testing.assert_allclose(sp.mae_oracle, np.array([0.375, 0.7 / 3, 0.15, 0.1]) / 0.375, rtol=1e-12)
    # Trapezoid over f = 0, 0.25, 0.5, 0.75 of the differences 0, 0, D, D':
    #   0.25 * ((0 + 0) / 2 + (0 + D) / 2 + (D + D') / 2) = 0.25 * (D + D' / 2).
    assert sp.ause_rmse == pytest.approx(0.25 * (D2 + D1 / 2), rel=1e-12)
    assert sp.ause_mae == pytest.approx(0.25 * (0.4 + 0.8 / 2), rel=1e-12)  # = 0.2
    assert sp.ause_rmse == pytest.approx(0.1670983, rel=1e-6)  # the same, as a number


def test_ause_by_hand_on_the_default_fractions():
    # f = 0, 0.01, ..., 0.99 on 4 pixels removes round(4 f) pixels (halves up):
    #   f = 0.00 .. 0.12 -> 0 removed (13 points), 0.13 .. 0.37 -> 1 (25 points),
    #   f = 0.38 .. 0.62 -> 2 (25 points),         0.63 .. 0.99 -> 3 (37 points).
    # The difference curve is 0 on the first 38 points, D2 on the next 25 and D1 on the
    # last 37; the trapezoid with step 0.01 is 0.01 * (sum of all points - (first + last) / 2)
    #   = 0.01 * (25 D2 + 37 D1 - D1 / 2) = 0.01 * (25 D2 + 36.5 D1).
    sp = M.sparsification(E4, S4)
    assert sp.fractions.shape == (100,)
    assert sp.ause_rmse == pytest.approx(0.01 * (25 * D2 + 36.5 * D1), rel=1e-12)
    assert sp.ause_mae == pytest.approx(0.01 * (25 * 0.4 + 36.5 * 0.8), rel=1e-12)  # = 0.392
    keep = np.concatenate([np.full(13, 4), np.full(25, 3), np.full(25, 2), np.full(37, 1)])
    method_by_kept = {4: 1.0, 3: np.sqrt(0.07) / RMSE_ALL, 2: np.sqrt(0.10) / RMSE_ALL, 1: 0.4 / RMSE_ALL}
    np.testing.assert_allclose(sp.rmse_method, [method_by_kept[k] for k in keep], rtol=1e-12)
    # The random ordering's AUSE is measured against the same oracle.
    assert sp.ause_rmse_random == pytest.approx(M.ause(sp.rmse_random, sp.rmse_oracle), rel=1e-12)
    # A sigma ordered like the error is the oracle: no area.
    assert M.sparsification(E4, np.abs(E4)).ause_rmse == 0.0


def test_ause_is_the_trapezoid_of_the_difference():
    # Curves 1, 1, 1 (method) and 1, 0.5, 0 (oracle) at f = 0, 0.5, 1: the difference
    # 0, 0.5, 1 is a line from 0 to 1, area 0.5; over unequal steps f = 0, 0.2, 1:
    # 0.2 * (0 + 0.5) / 2 + 0.8 * (0.5 + 1) / 2 = 0.05 + 0.6 = 0.65.
    assert M.ause([1, 1, 1], [1, 0.5, 0], [0, 0.5, 1]) == pytest.approx(0.5, rel=1e-12)
    assert M.ause([1, 1, 1], [1, 0.5, 0], [0, 0.2, 1]) == pytest.approx(0.65, rel=1e-12)


def test_a_partial_tie_is_removed_in_expectation():
    # e = 1, 2, 3, 4 with sigma 1, 2, 2, 3: p3 goes first, then one of the tied p1 / p2.
    # Kept 2: p0 and either p1 (e^2 = 4) or p2 (e^2 = 9), equally likely, so the expected
    # mean square is (1 + (4 + 9) / 2) / 2 = 3.75. The curve is sqrt(E[MSE]) / RMSE(all),
    # RMSE(all) = sqrt(30 / 4); kept 3: {1, 4, 9} -> 14 / 3; kept 1: {1} -> 1.
    errors = np.array([1.0, 2.0, 3.0, 4.0])
    curve = M.sparsification_curve(errors, np.array([1.0, 2.0, 2.0, 3.0]), np.array([0.0, 0.25, 0.5, 0.75]))
    np.testing.assert_allclose(curve, np.sqrt([7.5, 14 / 3, 3.75, 1.0] / np.float64(7.5)), rtol=1e-12)
    # MAE: kept 2 -> (1 + (2 + 3) / 2) / 2 = 1.75, over the mean |e| of 2.5.
    mae = M.sparsification_curve(errors, np.array([1.0, 2.0, 2.0, 3.0]), np.array([0.0, 0.25, 0.5, 0.75]), "mae")
    np.testing.assert_allclose(mae, np.array([2.5, 2.0, 1.75, 1.0]) / 2.5, rtol=1e-12)


# --- every pooled number of the accumulator, by hand ---------------------------------
#
# Two frames; float32 like real depth.
#   frame A (1 x 2): gt 2.0, 2.5        pred 2.08, 2.1        sigma 0.3, 0.1
#   frame B (1 x 3): gt 1.2, 0.5, 0     pred 2.0,  0 (none), 3.0   sigma 0.5, 0.05, 0.2
# The last pixel of B has no ground truth: not evaluated. Four pixels remain:
#   pixel  gt   pred   e      |e|   e^2     ratio max(p/g, g/p)   sigma used
#   q0     2.0  2.08   +0.08  0.08  0.0064  1.04                  0.3
#   q1     2.5  2.1    -0.4   0.4   0.16    2.5/2.1 = 1.190       0.1
#   q2     1.2  2.0    +0.8   0.8   0.64    2.0/1.2 = 1.667       0.5
#   q3     0.5  none   -0.5   0.5   0.25    inf (no prediction)   inf (no prediction)
GT_A, PRED_A, SIG_A = [[2.0, 2.5]], [[2.08, 2.1]], [[0.3, 0.1]]
GT_B, PRED_B, SIG_B = [[1.2, 0.5, 0.0]], [[2.0, 0.0, 3.0]], [[0.5, 0.05, 0.2]]


def _f32(a):
    return np.asarray(a, np.float32)


def test_pooled_accuracy_numbers_by_hand():
    acc = M.CompletionMetrics()
    assert acc.update(_f32(PRED_A), _f32(GT_A), _f32(SIG_A)) == 2
    assert acc.update(_f32(PRED_B), _f32(GT_B), _f32(SIG_B)) == 2
    r = acc.result()
    assert (r["n_frames"], r["n_pixels"]) == (2, 4)
    assert r["coverage"] == pytest.approx(3 / 4)
    assert r["rmse"] == pytest.approx(np.sqrt((0.0064 + 0.16 + 0.64 + 0.25) / 4), rel=1e-6)
    assert r["mae"] == pytest.approx((0.08 + 0.4 + 0.8 + 0.5) / 4, rel=1e-6)
    # delta < 1.05: q0; < 1.10: q0; < 1.25: q0, q1; < 1.5625: q0, q1; < 1.953: q0, q1, q2.
    expected_delta = {"delta_1.05": 1 / 4, "delta_1.10": 1 / 4, "delta_1.25": 2 / 4,
                      "delta_1.25^2": 2 / 4, "delta_1.25^3": 3 / 4}
    for name, share in expected_delta.items():
        assert r[name] == pytest.approx(share), name
    # |e| <= k sigma. k = 1: q0 (0.08 <= 0.3), q3 (infinite sigma); k = 2: also q2
    # (0.8 <= 1.0); k = 3: q1 still out (0.4 > 0.3).
    assert (r["calib_1sigma"], r["calib_2sigma"], r["calib_3sigma"]) == pytest.approx((2 / 4, 3 / 4, 3 / 4))
    # Mean of the finite sigmas of predicted pixels (q3's 0.05 is not one of them).
    assert r["mean_sigma"] == pytest.approx((0.3 + 0.1 + 0.5) / 3, rel=1e-6)


def test_pure_functions_by_hand():
    # The same four pixels as flat arrays (the no-ground-truth pixel of B dropped).
    gt, pred = _f32([2.0, 2.5, 1.2, 0.5]), _f32([2.08, 2.1, 2.0, 0.0])
    assert M.rmse(pred, gt) == pytest.approx(np.sqrt((0.0064 + 0.16 + 0.64 + 0.25) / 4), rel=1e-6)
    assert M.mae(pred, gt) == pytest.approx((0.08 + 0.4 + 0.8 + 0.5) / 4, rel=1e-6)
    np.testing.assert_allclose(M.delta_accuracy(pred, gt), [1 / 4, 1 / 4, 2 / 4, 2 / 4, 3 / 4])
    # The thresholds are strict and symmetric: ratio exactly 1.25 (over- or under-
    # predicting by that factor; both exact in binary) fails delta_1.25, passes 1.25^2.
    for p, g in ((1.25, 1.0), (1.0, 1.25)):
        np.testing.assert_array_equal(M.delta_accuracy(_f32([p]), _f32([g])), [0, 0, 0, 1, 1])
    # Calibration counts |e| <= k sigma (inclusive): e = -0.5 with sigma 0.25 is within 2.
    np.testing.assert_array_equal(M.calibration(np.array([-0.5]), np.array([0.25])), [0, 1, 1])


def test_pooled_ause_by_hand():
    # Method (largest sigma first): q3 (inf), q2 (0.5), q0 (0.3); q1 (0.1) stays.
    # Oracle (largest |e| first):   q2 (0.8), q3 (0.5), q1 (0.4); q0 (0.08) stays.
    # Mean squares, all: 1.0564 / 4 = 0.2641.
    #   kept 3: method {q0, q1, q2} 0.8064 / 3      oracle {q0, q1, q3} 0.4164 / 3
    #   kept 2: method {q0, q1}     0.1664 / 2      oracle {q0, q1}     0.1664 / 2
    #   kept 1: method {q1}         0.16            oracle {q0}         0.0064
    # Default fractions on 4 pixels (see above): 25 points at kept 3, 25 at kept 2, 37 at
    # kept 1, the last one halved by the trapezoid.
    acc = M.CompletionMetrics()
    acc.update(_f32(PRED_A), _f32(GT_A), _f32(SIG_A))
    acc.update(_f32(PRED_B), _f32(GT_B), _f32(SIG_B))
    r = acc.result()
    all_rmse = np.sqrt(0.2641)
    d3 = (np.sqrt(0.8064 / 3) - np.sqrt(0.4164 / 3)) / all_rmse
    d1 = (np.sqrt(0.16) - np.sqrt(0.0064)) / all_rmse
    assert r["ause_rmse"] == pytest.approx(0.01 * (25 * d3 + 36.5 * d1), rel=1e-5)
    # MAE, all: 1.78 / 4 = 0.445; kept 3: method 1.28 / 3, oracle 0.98 / 3; kept 2: 0.24
    # both; kept 1: method 0.4, oracle 0.08.
    assert r["ause_mae"] == pytest.approx(0.01 * (25 * (0.3 / 3) + 36.5 * 0.32) / 0.445, rel=1e-5)
    assert 0 < r["ause_rmse_random"] < 1


# --- SSIM -----------------------------------------------------------------------------
# SSIM(x, y) = (2 mx my + C1) (2 sxy + C2) / ((mx^2 + my^2 + C1) (sx^2 + sy^2 + C2)), local
# Gaussian moments (11 x 11, sigma 1.5), C1 = (0.01 L)^2, C2 = (0.03 L)^2, L = 1 m.
C1, C2 = 1e-4, 9e-4
BORDER = M.SSIM_WINDOW // 2  # pixels within this of an edge see the padding


def test_ssim_of_two_flat_images_by_hand():
    # No structure: every local variance and covariance is 0, so the contrast-structure
    # factor is C2 / C2 = 1 and SSIM = (2 * 2.0 * 2.1 + C1) / (2.0^2 + 2.1^2 + C1) everywhere.
    pred = np.full((24, 30), 2.0, np.float32)
    gt = np.full((24, 30), 2.1, np.float32)
    expected = (2 * 2.0 * 2.1 + C1) / (2.0**2 + 2.1**2 + C1)
    np.testing.assert_allclose(M.ssim_map(pred, gt), expected, atol=1e-6)
    assert M.ssim(pred, gt) == pytest.approx(expected, abs=1e-6)
    # A bigger offset lowers it: 1 - 0.5^2 / (2^2 + 2.5^2 + C1).
    assert M.ssim(pred, pred + np.float32(0.5)) == pytest.approx(1 - 0.25 / (4 + 6.25 + C1), abs=1e-6)


def test_ssim_of_an_offset_ramp_by_hand():
    # gt a plane (linear in u and v), pred = gt + c. Away from the borders the symmetric
    # window's mean of a linear image is its value g at the centre, and both images have
    # the same local variance, equal to their covariance, so the second factor is 1:
    #   SSIM = (2 g (g + c) + C1) / (g^2 + (g + c)^2 + C1) = 1 - c^2 / (g^2 + (g + c)^2 + C1).
    v, u = np.mgrid[0:32, 0:40]
    gt = (2.5 + 0.02 * u + 0.01 * v).astype(np.float64)
    c = 0.3
    pred = gt + c
    inner = np.s_[BORDER:-BORDER, BORDER:-BORDER]
    expected = 1 - c**2 / (gt**2 + (gt + c) ** 2 + C1)
    np.testing.assert_allclose(M.ssim_map(pred, gt)[inner], expected[inner], atol=1e-5)
    # ssim() averages the map over the evaluated pixels only.
    mask = np.zeros(gt.shape, bool)
    mask[inner] = True
    assert M.ssim(pred, gt, mask) == pytest.approx(expected[inner].mean(), abs=1e-5)


def _depth_scene(rng: np.random.Generator, shape=(48, 64)) -> np.ndarray:
    """A slanted wall 2.5-3.5 m away with a box at 1.4 m in front: depth-like values."""
    v, u = np.mgrid[0:shape[0], 0:shape[1]]
    depth = 2.5 + 0.015 * u + 0.005 * v + rng.uniform(-0.2, 0.2)
    top, left = rng.integers(5, 20), rng.integers(5, 30)
    depth[top:top + 15, left:left + 20] = 1.4
    return depth


@pytest.mark.parametrize("kind", ["uniform", "depth_fine_noise", "depth_coarse_noise"])
def test_ssim_matches_scikit_image(kind):
    """The same Gaussian window (11 x 11, sigma 1.5), population covariances and data
    range as scikit-image's ``structural_similarity``; compared where the window lies
    inside the image (the padding conventions differ at the borders)."""
    rng = np.random.default_rng({"uniform": 0, "depth_fine_noise": 1, "depth_coarse_noise": 2}[kind])
    if kind == "uniform":
        gt = rng.random((40, 50))
        pred = rng.random((40, 50))
    else:
        gt = _depth_scene(rng)
        noise = 0.003 if kind == "depth_fine_noise" else 0.05  # millimetres-scale vs 5 cm errors
        pred = gt + rng.normal(0, noise, gt.shape)
    gt, pred = gt.astype(np.float32), pred.astype(np.float32)
    mean, full = structural_similarity(pred.astype(np.float64), gt.astype(np.float64), win_size=11,
                                       gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
                                       data_range=M.SSIM_MAX_VAL, full=True)
    inner = np.s_[BORDER:-BORDER, BORDER:-BORDER]
    ours = M.ssim_map(pred, gt)
    np.testing.assert_allclose(ours[inner], full[inner], atol=1e-5)
    mask = np.zeros(gt.shape, bool)
    mask[inner] = True
    # scikit-image's mean is over the same inner pixels.
    assert M.ssim(pred, gt, mask) == pytest.approx(mean, abs=1e-5)
