"""Completion metrics: hand-computed values, sparsification/AUSE, calibration, pooling."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion import metrics as M


def test_rmse_mae_delta_hand_computed():
    gt = np.array([[1.0, 2.0, 4.0], [5.0, 0.0, np.nan]], np.float32)  # last two: no GT
    pred = np.array([[1.0, 2.2, 3.0], [0.0, 7.0, 7.0]], np.float32)  # 5.0 has no prediction
    errors = np.array([0.0, 0.2, -1.0, -5.0])
    assert M.rmse(pred, gt) == pytest.approx(np.sqrt(np.mean(errors**2)), rel=1e-6)
    assert M.mae(pred, gt) == pytest.approx(np.mean(np.abs(errors)), rel=1e-6)
    # ratios: 1, 1.1, 4/3, inf (missing prediction)
    deltas = M.delta_accuracy(pred, gt)
    np.testing.assert_allclose(deltas, [0.25, 0.25, 0.5, 0.75, 0.75])
    region = np.array([[False, True, True], [False, True, True]])
    assert M.rmse(pred, gt, region) == pytest.approx(np.sqrt((0.04 + 1.0) / 2), rel=1e-5)
    assert np.isnan(M.rmse(pred, gt, np.zeros_like(region)))


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="same shape"):
        M.rmse(np.ones((3, 3)), np.ones((3, 4)))


def test_ssim_identical_images_is_one_and_noise_lowers_it():
    rng = np.random.default_rng(0)
    gt = (2.0 + rng.random((40, 50))).astype(np.float32)
    assert M.ssim(gt, gt) == pytest.approx(1.0, abs=1e-5)
    noisy = gt + rng.normal(0, 0.2, gt.shape).astype(np.float32)
    assert M.ssim(noisy, gt) < 0.9
    # Pixels without ground truth take the prediction's value: they cannot lower SSIM.
    holes = np.zeros_like(gt, dtype=bool)
    holes[10:20, 10:30] = True
    pred = gt.copy()
    pred[holes] = 9.0
    gt_with_holes = np.where(holes, 0.0, gt).astype(np.float32)
    assert M.ssim(pred, gt_with_holes) == pytest.approx(1.0, abs=1e-5)
    assert M.ssim(pred, gt) < 0.95


def test_sparsification_curve_hand_computed():
    errors = np.array([1.0, 2.0, 3.0, 4.0])
    fractions = np.array([0.0, 0.25, 0.5, 0.75])
    good = M.sparsification_curve(errors, np.array([1, 2, 3, 4.0]), fractions)
    total = np.sqrt(30 / 4)
    np.testing.assert_allclose(good, [1.0, np.sqrt(14 / 3) / total, np.sqrt(5 / 2) / total, 1 / total])
    bad = M.sparsification_curve(errors, np.array([4, 3, 2, 1.0]), fractions)
    np.testing.assert_allclose(bad, [1.0, np.sqrt(29 / 3) / total, np.sqrt(25 / 2) / total, 4 / total])
    mae = M.sparsification_curve(errors, np.array([1, 2, 3, 4.0]), fractions, "mae")
    np.testing.assert_allclose(mae, [1.0, 2 / 2.5, 1.5 / 2.5, 1 / 2.5])
    # A tie is removed as a group in expectation: constant sigma gives a flat RMSE curve.
    flat = M.sparsification_curve(errors, np.ones(4), fractions)
    np.testing.assert_allclose(flat, 1.0)
    with pytest.raises(ValueError):
        M.sparsification_curve(errors, errors, fractions, "median")


def test_ause_zero_when_sigma_orders_like_the_error():
    rng = np.random.default_rng(1)
    errors = rng.normal(0, 0.3, 20000)
    sigma = 0.01 + 3 * np.abs(errors) ** 2  # monotone in |error|: the oracle's order
    sp = M.sparsification(errors, sigma)
    assert sp.ause_rmse == pytest.approx(0.0, abs=1e-12)
    assert sp.ause_mae == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(sp.rmse_method, sp.rmse_oracle)
    # The reverse order is far worse than random.
    worst = M.sparsification(errors, 1.0 / (np.abs(errors) + 1e-6))
    assert worst.ause_rmse > 1.5 * sp.ause_rmse_random > 0


def test_random_ordering_gives_its_expected_ause():
    rng = np.random.default_rng(2)
    errors = rng.standard_t(4, 200000) * 0.1
    sp = M.sparsification(errors, rng.random(errors.size), seed=3)
    # A random order keeps the expected RMSE at 1 for every fraction, so the expected
    # AUSE is the area between 1 and the oracle curve.
    expected = M.ause(np.ones_like(sp.fractions), sp.rmse_oracle, sp.fractions)
    assert sp.ause_rmse_random == pytest.approx(expected, abs=0.02)
    assert sp.ause_rmse == pytest.approx(expected, abs=0.02)  # the uninformative sigma
    # A constant sigma (one big tie) gives exactly that expectation.
    const = M.sparsification(errors, np.full(errors.size, 0.1))
    assert const.ause_rmse == pytest.approx(expected, rel=1e-9)
    # Deterministic given the seed.
    again = M.sparsification(errors, rng.random(errors.size), seed=3)
    assert again.ause_rmse_random == sp.ause_rmse_random


def test_calibration_of_gaussian_errors_with_true_sigma():
    rng = np.random.default_rng(4)
    sigma = rng.uniform(0.01, 0.5, 300000)
    errors = rng.normal(0, sigma)
    shares = M.calibration(errors, sigma)
    np.testing.assert_allclose(shares, M.GAUSSIAN_CALIBRATION, atol=0.005)
    # Overconfident sigma (half the truth) is visibly miscalibrated.
    assert M.calibration(errors, sigma / 2)[0] < 0.45


def test_accumulator_pools_frames_like_one_array():
    rng = np.random.default_rng(5)
    gts = [rng.uniform(1, 4, (30, 40)).astype(np.float32) for _ in range(3)]
    preds = [g + rng.normal(0, 0.1, g.shape).astype(np.float32) for g in gts]
    sigmas = [np.abs(p - g) + rng.uniform(0, 0.05, g.shape).astype(np.float32) for p, g in zip(preds, gts)]
    gts[1][:5] = 0.0  # rows without ground truth are not evaluated
    acc = M.CompletionMetrics()
    for p, g, s in zip(preds, gts, sigmas):
        acc.update(p, g, s)
    r = acc.result()
    mask = np.concatenate([g.ravel() > 0 for g in gts])
    err = (np.concatenate([p.ravel() for p in preds]) - np.concatenate([g.ravel() for g in gts]))[mask]
    sig = np.concatenate([s.ravel() for s in sigmas])[mask]
    assert r["n_frames"] == 3 and r["n_pixels"] == mask.sum()
    assert r["rmse"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-5)
    assert r["mae"] == pytest.approx(np.mean(np.abs(err)), rel=1e-5)
    assert r["coverage"] == 1.0
    sp = M.sparsification(err, sig)
    assert r["ause_rmse"] == pytest.approx(sp.ause_rmse, rel=1e-4)
    assert r["calib_1sigma"] == pytest.approx(np.mean(np.abs(err) <= sig), rel=1e-6)
    assert 0 < r["ssim"] < 1
    assert r["ause_rmse"] < r["ause_rmse_random"]


def test_accumulator_region_missing_predictions_and_sigma_consistency():
    gt = np.full((10, 10), 2.0, np.float32)
    pred = gt.copy()
    pred[:, :5] = 0.0  # no prediction on the left half
    region = np.zeros((10, 10), bool)
    region[:, 3:7] = True
    acc = M.CompletionMetrics()
    acc.update(pred, gt, np.full((10, 10), 0.1, np.float32), region=region)
    r = acc.result()
    assert r["n_pixels"] == 40
    assert r["coverage"] == pytest.approx(0.5)
    assert r["rmse"] == pytest.approx(np.sqrt(0.5 * 4.0))
    assert r["delta_1.25^3"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="sigma"):
        acc.update(pred, gt)  # sigma on one frame, none on the next


def test_accumulator_subsampling_bounds_memory_and_keeps_ause():
    rng = np.random.default_rng(6)
    full = M.CompletionMetrics()
    capped = M.CompletionMetrics(max_pixels=20000, seed=1)
    for _ in range(8):
        gt = rng.uniform(1, 4, (100, 100)).astype(np.float32)
        s = rng.uniform(0.01, 0.3, gt.shape).astype(np.float32)
        pred = gt + rng.normal(0, s).astype(np.float32)
        full.update(pred, gt, s)
        capped.update(pred, gt, s)
    assert capped.pooled_errors.size <= 20000
    assert capped.pooled_errors.size > 5000
    rf, rc = full.result(), capped.result()
    assert rc["rmse"] == rf["rmse"]  # sums stay exact
    assert rc["ause_rmse"] == pytest.approx(rf["ause_rmse"], abs=0.01)


def test_reliability_curve_is_the_diagonal_for_a_true_sigma_and_below_for_a_small_one():
    rng = np.random.default_rng(4)
    sigma = rng.uniform(0.05, 0.5, 200_000)
    errors = rng.normal(0.0, sigma)
    levels = M.RELIABILITY_LEVELS
    np.testing.assert_allclose(M.reliability_curve(errors, sigma), levels, atol=0.005)
    # k = 1 at 68.3 %: the same share as calibration's 1 sigma.
    k1 = levels.index(0.683)
    assert M.reliability_curve(errors, sigma)[k1] == pytest.approx(M.calibration(errors, sigma, (1.0,))[0], abs=1e-3)
    assert np.all(M.reliability_curve(errors, sigma / 2) < np.asarray(levels) - 0.02)
    with pytest.raises(ValueError):
        M.reliability_curve(errors, sigma, (0.5, 1.0))


def test_error_histogram_shares_and_overflow():
    errors = np.array([-3.0, -0.5, -0.4, 0.0, 0.1, 0.1, 2.5, 3.0])
    h = M.error_histogram(errors, limit_m=1.0, bins=4)  # bins of 0.5 m from -1 to 1
    assert h["edges_m"] == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert h["share"] == [0.0, 2 / 8, 3 / 8, 0.0]  # [-0.5, 0) holds -0.5 and -0.4; [0, 0.5) 0, 0.1, 0.1
    assert (h["below"], h["above"], h["n"]) == (1 / 8, 2 / 8, 8)
    assert sum(h["share"]) + h["below"] + h["above"] == pytest.approx(1.0)


def test_normal_angles_hand_computed():
    z = [0.0, 0.0, -1.0]
    pred = np.array([[z, [0.0, 1.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, 0.0]]])  # 0, 90, 180 deg, undefined
    gt = np.array([[z, z, z, z]])
    angle = M.normal_angle_deg(pred, gt)
    np.testing.assert_allclose(angle[0, :3], [0.0, 90.0, 180.0], atol=1e-6)
    assert np.isnan(angle[0, 3])
    tilted = np.array([0.0, np.sin(np.radians(10.0)), -np.cos(np.radians(10.0))])
    assert M.normal_angle_deg(tilted, np.array(z)) == pytest.approx(10.0, abs=1e-6)
    with pytest.raises(ValueError, match="normals"):
        M.normal_angle_deg(np.ones((2, 3)), np.ones((3, 3)))


def test_normal_metrics_pool_defined_pixels_only():
    rng = np.random.default_rng(0)
    gt = np.tile([0.0, 0.0, -1.0], (6, 1))
    errors = np.array([5.0, 15.0, 25.0, 40.0])
    pred = np.stack([[0.0, np.sin(np.radians(e)), -np.cos(np.radians(e))] for e in errors]
                    + [[0.0, 0.0, 0.0], rng.normal(size=3)])  # undefined prediction, and one outside the mask
    mask = np.array([True] * 5 + [False])
    m = M.normal_metrics(pred, gt, mask)
    assert m["pixels"] == 4 and m["coverage"] == pytest.approx(4 / 5)
    assert m["mean_deg"] == pytest.approx(errors.mean(), abs=1e-6)
    assert m["median_deg"] == pytest.approx(20.0, abs=1e-6)
    assert (m["within_11.25"], m["within_22.5"], m["within_30"]) == (0.25, 0.5, 0.75)
    empty = M.normal_metrics(pred, gt, np.zeros(6, bool))
    assert empty["pixels"] == 0 and np.isnan(empty["mean_deg"])


def test_overshoot_share_lower_bound_and_volume_hand_computed():
    gt = np.array([[2.0, 2.0, 4.0, 4.0]])
    pred = np.array([[2.05, 3.0, 3.0, 5.0]])  # +2.5 % (not counted), +50 %, -25 %, +25 %
    sigma = np.array([[0.1, 0.5, 0.1, 1.5]])  # 3.0 - 0.5 still beyond 2.1; 5.0 - 1.5 not beyond 4.2
    fx, fy = 100.0, 200.0
    # Frustum volumes of the two overshooting pixels: (p^3 - g^3) / (3 fx fy).
    expected = ((3.0**3 - 2.0**3) + (5.0**3 - 4.0**3)) / (3 * fx * fy)
    assert M.overshoot_volume(pred, gt, fx, fy) == pytest.approx(expected)
    acc = M.CompletionMetrics()
    for _ in range(2):  # two identical frames: shares unchanged, volume per frame unchanged
        acc.update(pred, gt, sigma, focal=(fx, fy))
    r = acc.result()
    assert r["overshoot"] == pytest.approx(2 / 4)
    assert r["overshoot_1sigma"] == pytest.approx(1 / 4)
    assert r["overshoot_m3_per_frame"] == pytest.approx(expected)
    # Without focal lengths there is no volume; mixing frames with and without is refused.
    plain = M.CompletionMetrics()
    plain.update(pred, gt)
    assert np.isnan(plain.result()["overshoot_m3_per_frame"]) and "overshoot_1sigma" not in plain.result()
    with pytest.raises(ValueError, match="focal"):
        plain.update(pred, gt, focal=(fx, fy))
    # A pixel left without prediction is not an overshoot (it carves nothing).
    assert M.overshoot_volume(np.zeros_like(gt), gt, fx, fy) == 0.0
