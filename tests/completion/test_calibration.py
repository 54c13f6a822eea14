"""Calibration of sigma and lower bounds: recovery of known error laws, nominal coverage
on fresh draws, regimes, storage and corrupt calibrations."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion.calibration import (
    Calibration,
    check_checkpoint,
    file_sha256,
    load_calibration,
    save_calibration,
    CalibrationSamples,
    coverage,
    depth_at_error,
    fit_calibration,
    hole_distance,
    hole_features,
    normalised_error,
    regime_index,
    regime_names,
    sigma_scale,
    weighted_quantile,
)
from pdcmap.completion.checkpoint import load_checkpoint
from pdcmap.completion.pipeline import DEFAULT_CALIBRATION, DEFAULT_MODEL
from pdcmap.errors import CheckpointError, ConfigError, DataError


def draw(n, rng, true_scale=2.0, shift=0.0, law="normal", measured_share=0.2, dist=None):
    """Pixels whose true depth deviates from the completion by ``true_scale`` predicted
    sigmas (Gaussian or Laplace, shifted by ``shift`` sigmas; positive = overshoot)."""
    true = rng.uniform(1.0, 8.0, n)
    sigma = 0.05 * true * rng.uniform(0.5, 1.5, n)
    noise = rng.standard_normal(n) if law == "normal" else rng.laplace(0, 1 / np.sqrt(2), n)
    depth = true + (shift + true_scale * noise) * sigma
    return {"depth": depth, "sigma": sigma, "true": true,
            "measured": rng.random(n) < measured_share,
            "dist": rng.uniform(0, 0.2, n) if dist is None else dist}


def test_sigma_scale_recovers_gaussian_factor():
    rng = np.random.default_rng(0)
    for k in (0.5, 1.0, 3.0):
        assert sigma_scale(np.abs(k * rng.standard_normal(200_000))) == pytest.approx(k, rel=0.02)


def test_fit_recovers_scale_and_quantiles_per_regime():
    rng = np.random.default_rng(1)
    near = draw(60_000, rng, true_scale=0.5, dist=rng.uniform(0, 0.01, 60_000))  # sigma too wide
    far = draw(60_000, rng, true_scale=3.0, shift=1.0, dist=rng.uniform(0.1, 0.3, 60_000))  # too narrow
    data = {k: np.concatenate([near[k], far[k]]) for k in near}
    cal = fit_calibration(data, bins={"dist": (0.05,)}, space="linear")
    names = regime_names(cal.bins)
    assert names[1].startswith("hole dist [-inf, 0.05)") and len(cal.scales) == 3
    assert cal.scales[1] == pytest.approx(0.5, rel=0.05)
    assert cal.scales[2] == pytest.approx(np.sqrt(1 + 1 / 9) * 3, rel=0.1)  # shift widens |u|
    # quantiles of u in the far regime: N(1, 3^2)
    q90 = np.interp(0.9, cal.levels, cal.quantiles[2])
    assert q90 == pytest.approx(1.0 + 3.0 * 1.2816, abs=0.1)


@pytest.mark.parametrize("law", ["normal", "laplace"])
@pytest.mark.parametrize("space", ["log", "linear"])
def test_coverage_on_fresh_draws_is_nominal(law, space):
    rng = np.random.default_rng(2)
    fit = draw(100_000, rng, true_scale=2.5, shift=0.8, law=law)
    cal = fit_calibration(fit, bins={"dist": (0.05, 0.1)}, space=space)
    new = draw(100_000, np.random.default_rng(3), true_scale=2.5, shift=0.8, law=law)
    holes = ~new["measured"]
    sub = {k: v[holes] for k, v in new.items()}
    features = {"measured": sub["measured"], "dist": sub["dist"], "depth": sub["depth"]}
    before = coverage(sub["depth"], sub["sigma"], sub["true"])
    s_cal = cal.calibrated_sigma(None, sub["depth"], sub["sigma"], features)
    lower = {q: cal.lower_bound(None, sub["depth"], sub["sigma"], q, features) for q in (0.05, 0.1, 0.2)}
    after = coverage(sub["depth"], s_cal, sub["true"], lower)
    assert before["within_1sigma"] < 0.4  # the uncalibrated sigma is far too narrow
    assert 0.6 <= after["within_1sigma"] <= 0.76 and 0.9 <= after["within_2sigma"] <= 0.98
    for q in (0.05, 0.1, 0.2):
        assert after[f"above_lb_q{q:g}"] == pytest.approx(1 - q, abs=0.01)


def test_regimes_measured_and_bins():
    measured = np.array([True, False, False, False, False])
    feats = {"dist": np.array([0, 0.005, 0.02, 0.02, 0.5]), "depth": np.array([1, 1, 1, 7, 7.0])}
    bins = {"dist": (0.01, 0.1), "depth": (6.0,)}
    r = regime_index(measured, feats, bins)
    assert r.tolist() == [0, 1, 3, 4, 6]
    assert regime_names(bins)[4] == "hole dist [0.01, 0.1) depth [6, inf)"


def test_hole_distance_in_image_widths():
    raw = np.zeros((10, 20), np.float32)
    raw[:, 0] = 2.0
    d = hole_distance(raw)
    assert d[0, 0] == 0 and d[3, 10] == pytest.approx(10 / 20)
    assert np.isinf(hole_distance(np.zeros((4, 4)))).all()


def test_inverse_of_normalised_error():
    rng = np.random.default_rng(4)
    depth, sigma, u = rng.uniform(1, 5, 100), rng.uniform(0.05, 0.5, 100), rng.normal(0, 2, 100)
    for space in ("log", "linear"):
        true = depth_at_error(depth, sigma, u, space)
        np.testing.assert_allclose(normalised_error(depth, sigma, true, space), u, rtol=1e-6, atol=1e-9)


def test_samples_from_frames_fit_like_arrays():
    rng = np.random.default_rng(5)
    samples = CalibrationSamples(keep_measured=1.0)
    for _ in range(3):
        true = rng.uniform(1, 4, (30, 40))
        raw = np.where(rng.random((30, 40)) < 0.5, true, 0.0)
        raw[:, 20:] = 0  # a wide hole
        sigma = np.full_like(true, 0.1)
        depth = true + 0.2 * rng.standard_normal(true.shape)
        assert samples.add(raw, depth, sigma, true) == true.size
    a = samples.arrays()
    assert len(samples) == 3 * 30 * 40 and samples.n_frames == 3
    assert a["dist"].max() > 0.4 and a["measured"].mean() == pytest.approx(0.25, abs=0.05)
    cal = fit_calibration(samples, bins={"dist": (0.05,)}, min_count=100)
    assert cal.scales[1:] == pytest.approx(2.0, rel=0.1)
    with pytest.raises(ValueError, match="differ in shape"):
        samples.add(raw, depth[:, :5], sigma, true)


def test_sparse_regimes_fall_back_to_pooled_holes():
    rng = np.random.default_rng(6)
    data = draw(20_000, rng, true_scale=2.0, dist=np.full(20_000, 0.001))
    cal = fit_calibration(data, bins={"dist": (0.01,)}, min_count=1000)
    assert cal.counts[2] == 0
    assert cal.scales[2] == cal.scales[1] == pytest.approx(2.0, rel=0.05)
    np.testing.assert_array_equal(cal.quantiles[2], cal.quantiles[1])


def test_dict_round_trip_keeps_results():
    rng = np.random.default_rng(7)
    cal = fit_calibration(draw(20_000, rng), info={"fitted_on": ["a", "b"]})
    back = Calibration.from_dict(cal.to_dict(), "x.pt")
    assert back.bins == cal.bins and back.space == cal.space and back.info == {"fitted_on": ["a", "b"]}
    raw = np.where(rng.random((20, 30)) < 0.5, 2.0, 0.0)
    depth, sigma = rng.uniform(1, 5, (20, 30)), rng.uniform(0.1, 0.3, (20, 30))
    np.testing.assert_array_equal(back.lower_bound(raw, depth, sigma, 0.1), cal.lower_bound(raw, depth, sigma, 0.1))
    np.testing.assert_array_equal(back.calibrated_sigma(raw, depth, sigma), cal.calibrated_sigma(raw, depth, sigma))


@pytest.mark.parametrize("damage, message", [
    (lambda d: d.pop("quantiles"), "lacks quantiles"),
    (lambda d: d.__setitem__("quantiles", d["quantiles"][:-1]), "quantiles have shape"),
    (lambda d: d["quantiles"][1].reverse(), "non-decreasing"),
    (lambda d: d["scales"].__setitem__(0, float("nan")), "finite and positive"),
    (lambda d: d.__setitem__("format", "x"), "format"),
    (lambda d: d.__setitem__("bins", {"colour": [1.0]}), "bins must be"),
    (lambda d: d.__setitem__("levels", "abc"), "non-numeric|levels"),
])
def test_corrupt_calibration_is_a_clear_error(damage, message):
    d = fit_calibration(draw(10_000, np.random.default_rng(8))).to_dict()
    damage(d)
    with pytest.raises(CheckpointError, match=message) as info:
        Calibration.from_dict(d, "model.pt")
    assert "model.pt" in str(info.value)


def test_lower_bound_rejects_bad_levels():
    cal = fit_calibration(draw(10_000, np.random.default_rng(9)))
    one = np.ones((2, 2))
    with pytest.raises(ValueError, match="q must"):
        cal.lower_bound(one, one, one, 1.5)
    with pytest.raises(ValueError, match="quantile level"):
        cal.lower_bound(one, one, one, 0.0001)


def test_weighted_quantile_and_balanced_fit():
    rng = np.random.default_rng(10)
    x = rng.normal(size=5000)
    np.testing.assert_allclose(weighted_quantile(x, np.array([0.1, 0.5, 0.9]), np.ones(5000)),
                               np.quantile(x, [0.1, 0.5, 0.9]), atol=0.01)
    # a big sequence with small errors and a small one with large overshoots
    big = draw(90_000, rng, true_scale=1.0)
    small = draw(10_000, rng, true_scale=1.0, shift=6.0)
    data = {k: np.concatenate([big[k], small[k]]) for k in big}
    data["group"] = np.repeat([0, 1], [90_000, 10_000])
    pooled = fit_calibration(data, bins={}, space="linear")
    balanced = fit_calibration(data, bins={}, space="linear", balance=True)
    median = lambda cal: np.interp(0.5, cal.levels, cal.quantiles[1])  # noqa: E731
    assert abs(median(pooled)) < 0.3  # the big sequence sets it
    assert 1.0 < median(balanced) < 5.0  # halfway between the two sequences' errors
    assert balanced.scales[1] > pooled.scales[1]


def test_ratio_feature_is_extrapolation_beyond_the_nearest_measurement():
    raw = np.zeros((4, 8), np.float32)
    raw[:, 0] = 2.0
    depth = np.full((4, 8), 3.0, np.float32)
    f = hole_features(raw, depth, np.full((4, 8), 0.3))
    assert f["ratio"][0, 5] == pytest.approx(1.5) and f["rel_sigma"][0, 5] == pytest.approx(0.1)
    assert f["measured"][:, 0].all() and not f["measured"][:, 1:].any()


def test_calibration_file_round_trip_and_damage(tmp_path):
    rng = np.random.default_rng(7)
    cal = fit_calibration(draw(20_000, rng), bins={}, info={"fitted_on": ["toy"]})
    path = save_calibration(cal, tmp_path / "cal.json")
    back = load_calibration(path)
    assert back.fingerprint() == cal.fingerprint() and back.info == {"fitted_on": ["toy"]}
    fresh = draw(5_000, rng)
    np.testing.assert_array_equal(back.calibrated_sigma(None, fresh["depth"], fresh["sigma"], fresh),
                                  cal.calibrated_sigma(None, fresh["depth"], fresh["sigma"], fresh))
    text = path.read_text()
    path.write_text(text[: len(text) // 2])  # truncated
    with pytest.raises(CheckpointError, match="invalid JSON") as exc:
        load_calibration(path)
    assert str(path) in str(exc.value)
    path.write_text(text.replace('"scales"', '"scale"'))
    with pytest.raises(CheckpointError, match="lacks scales"):
        load_calibration(path)
    with pytest.raises(DataError, match="calibration file"):
        load_calibration(tmp_path / "missing.json")


def test_check_checkpoint_refuses_another_model(tmp_path):
    model, other = tmp_path / "a.pt", tmp_path / "b.pt"
    model.write_bytes(b"weights a")
    other.write_bytes(b"weights b")
    cal = fit_calibration(draw(5_000, np.random.default_rng(8)), bins={},
                          info={"checkpoint": str(model), "checkpoint_sha256": file_sha256(model)})
    check_checkpoint(cal, model)  # its own: fine
    with pytest.raises(ConfigError, match="fitted for another checkpoint"):
        check_checkpoint(cal, other, where="cal.json")
    cal.info.pop("checkpoint_sha256")
    check_checkpoint(cal, other)  # nothing recorded: not checked


def test_shipped_calibration_file_is_for_the_shipped_model():
    cal = load_calibration(DEFAULT_CALIBRATION)
    check_checkpoint(cal, DEFAULT_MODEL)  # a retrained default.pt needs a new calibration file
    assert all("synth/val" in p for p in cal.info["fitted_on"])  # the training generator's validation scenes
    assert cal.scales[0] > 0 and cal.scales[1] > 1  # holes: the network's sigma too narrow on the fit frames
    # opt-in: the shipped checkpoint itself carries none, so the default sigma is the network's
    assert "calibration" not in (load_checkpoint(DEFAULT_MODEL).get("metadata") or {})
