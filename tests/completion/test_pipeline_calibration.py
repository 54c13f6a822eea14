"""The pipeline applies a checkpoint's calibration: calibrated sigma, lower bounds,
``calibrated=False``, and corrupt calibrations; ``save_with_metadata`` and the fit loop."""

from __future__ import annotations

import numpy as np
import pytest

from completion_toy import one_thread, randomise, tiny_model_config, toy_frame, toy_sequence  # noqa: F401
from pdcmap.completion.calibration import Calibration, CalibrationSamples, collect_samples, fit_calibration
from pdcmap.completion.checkpoint import load_checkpoint, make_checkpoint, save_checkpoint, save_with_metadata
from pdcmap.completion.networks import build_networks
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.errors import CheckpointError

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    cfg = tiny_model_config()
    nets = build_networks(cfg)
    for i, net in enumerate(nets.values()):
        randomise(net, seed=20 + i)
    return save_checkpoint(tmp_path_factory.mktemp("m") / "m.pt", make_checkpoint("model", cfg, nets))


@pytest.fixture(scope="module")
def calibration(model_path):
    pipe = CompletionPipeline.from_checkpoint(model_path)
    samples = collect_samples(pipe, [toy_sequence(6, seed=1)], batch_size=3, progress=False,
                              samples=CalibrationSamples(keep_measured=1.0))
    return fit_calibration(samples, bins={"dist": (0.05,)}, min_count=50, info={"fitted_on": ["toy1"]})


@pytest.fixture(scope="module")
def calibrated_path(model_path, calibration, tmp_path_factory):
    out = tmp_path_factory.mktemp("c") / "calibrated.pt"
    return save_with_metadata(model_path, out, {"calibration": calibration.to_dict()})


def test_fit_loop_fits_the_network_sigma(model_path, calibration):
    """On the toy frames the untrained network's errors are far beyond its sigma:
    the calibration widens it, and then covers the fit frames as nominal."""
    assert calibration.counts[0] > 0 and calibration.counts[1:].sum() > 0
    assert np.all(calibration.scales[1:] > 1.0)
    with pytest.raises(ValueError, match="calibrated=False"):
        collect_samples(CompletionPipeline.from_checkpoint(model_path, calibration=calibration), [toy_sequence(1)])


def test_save_with_metadata_keeps_weights(model_path, calibrated_path):
    a, b = load_checkpoint(model_path), load_checkpoint(calibrated_path)
    for name in a["networks"]:
        for key, tensor in a["networks"][name].items():
            assert (b["networks"][name][key] == tensor).all()
    assert "calibration" in b["metadata"] and "calibration" not in a["metadata"]
    assert b["metadata"]["created"] == a["metadata"]["created"]


def test_pipeline_applies_the_calibration(model_path, calibrated_path, calibration):
    plain = CompletionPipeline.from_checkpoint(model_path)
    cal = CompletionPipeline.from_checkpoint(calibrated_path)
    off = CompletionPipeline.from_checkpoint(calibrated_path, calibrated=False)
    assert plain.calibration is None and off.calibration is None and cal.calibration is not None
    assert cal.calibration.info == {"fitted_on": ["toy1"]}
    f = toy_frame(7)
    d0, s0 = plain.complete(f.rgb, f.depth)
    d1, s1 = cal.complete(f.rgb, f.depth)
    d2, s2 = off.complete(f.rgb, f.depth)
    np.testing.assert_array_equal(d0, d1)
    np.testing.assert_array_equal(s0, s2)
    np.testing.assert_allclose(s1, calibration.calibrated_sigma(f.depth, d0, s0), rtol=1e-6)
    assert not np.allclose(s1, s0)
    lower = cal.lower_bound(f.rgb, f.depth, q=0.1)
    np.testing.assert_allclose(lower, calibration.lower_bound(f.depth, d0, s0, 0.1), rtol=1e-5)
    assert lower.shape == f.depth.shape and np.all(lower >= 0)
    d3, s3, bounds = cal.complete_with_bounds(f.rgb, f.depth, (0.05, 0.2))
    assert np.all(bounds[0.05] <= bounds[0.2] + 1e-6)
    np.testing.assert_array_equal(s3, s1)
    with pytest.raises(ValueError, match="no calibration"):
        plain.lower_bound(f.rgb, f.depth)
    assert "calibrated=True" in repr(cal)


def test_lower_bound_covers_fresh_frames(calibrated_path):
    """Frames of another seed, like those of the fit: the bound holds about as often as nominal."""
    cal = CompletionPipeline.from_checkpoint(calibrated_path)
    above, n = 0, 0
    for f in toy_sequence(4, seed=2):
        _, _, bounds = cal.complete_with_bounds(f.rgb, f.depth, (0.1,))
        holes = f.depth <= 0
        above += int(np.sum(f.depth_gt[holes] >= bounds[0.1][holes]))
        n += int(holes.sum())
    assert 0.75 <= above / n <= 0.99


@pytest.mark.parametrize("damage, message", [
    (lambda c: c.__setitem__("scales", c["scales"][:1]), "scales / counts"),
    (lambda c: c.__setitem__("quantiles", "truncated"), "non-numeric|quantiles"),
    (lambda c: c.__setitem__("version", 99), "calibration version 99"),
])
def test_corrupt_calibration_in_a_checkpoint_is_a_clear_error(model_path, calibration, tmp_path, damage, message):
    data = calibration.to_dict()
    damage(data)
    bad = save_with_metadata(model_path, tmp_path / "bad.pt", {"calibration": data})
    with pytest.raises(CheckpointError, match=message) as info:
        CompletionPipeline.from_checkpoint(bad)
    assert "bad.pt" in str(info.value)
    assert CompletionPipeline.from_checkpoint(bad, calibrated=False).calibration is None


def test_calibration_round_trips_through_a_checkpoint(calibrated_path, calibration):
    back = Calibration.from_dict(load_checkpoint(calibrated_path)["metadata"]["calibration"])
    np.testing.assert_array_equal(back.quantiles, calibration.quantiles)
    np.testing.assert_array_equal(back.scales, calibration.scales)
