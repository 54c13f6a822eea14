"""``pdcmap calibrate`` and ``pdcmap complete --lower-bound`` / ``--uncalibrated`` on a tiny model."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import torch

import pdcmap.cli as cli
from pdcmap.completion.calibration import Calibration, file_sha256, load_calibration
from pdcmap.completion.checkpoint import load_checkpoint, make_checkpoint, save_checkpoint
from pdcmap.completion.completed_io import read_completion
from pdcmap.completion.config import ModelConfig
from pdcmap.completion.networks import build_networks


@pytest.fixture(autouse=True)
def only_these_commands(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", ["calibrate", "complete"])


@pytest.fixture
def tiny_model(tmp_path):
    """Tiny networks with random weights (as tests/completion/completion_toy.py builds)."""
    cfg = ModelConfig(width=8, normals_width=4, boundary_width=4, bc_width=4, image_width=64, aux_downsample=2)
    nets = build_networks(cfg)
    g = torch.Generator().manual_seed(30)
    with torch.no_grad():
        for net in nets.values():
            for p in net.parameters():
                p.add_(torch.randn(p.shape, generator=g) * 0.3 / max(1, p[0].numel()) ** 0.5)
    return save_checkpoint(tmp_path / "m.pt", make_checkpoint("model", cfg, nets))


def test_calibrate_then_complete_with_lower_bound(tmp_path, tiny_model, holey_layout, capsys):
    out = tmp_path / "cal.pt"
    rc = cli.main(["calibrate", "--checkpoint", str(tiny_model), "--data", str(holey_layout), "--out", str(out),
                   "--dist-bins", "0.05", "--depth-bins", "none", "--min-count", "20", "--keep-measured", "1",
                   "--no-progress"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert "within 1 / 2 sigma" in printed and f"wrote {out}" in printed
    cal = Calibration.from_dict(load_checkpoint(out)["metadata"]["calibration"], out)
    assert cal.bins == {"dist": (0.05,)} and cal.info["n_frames"] == 4
    assert cal.info["fitted_on"] == [str(holey_layout)] or str(holey_layout) in cal.info["fitted_on"][0]
    assert 0.0 <= cal.info["hole_coverage_after"]["within_1sigma"] <= 1.0

    comp = tmp_path / "completed"
    rc = cli.main(["complete", str(holey_layout), "--checkpoint", str(out), "--out", str(comp),
                   "--lower-bound", "0.1", "--no-progress"])
    assert rc == 0 and "calibrated sigma and lower bound at q = 0.1" in capsys.readouterr().out
    meta = yaml.safe_load((comp / "completion.yaml").read_text())
    assert meta["lower_bound_q"] == 0.1 and meta["calibration"] == cal.fingerprint()
    seq = read_completion(comp)
    frame = seq[1]
    lower, depth = frame.extras["lower_bound"], frame.extras["depth_completed"]
    assert lower.shape == depth.shape and np.all(lower >= 0) and np.any(lower > 0)
    # resume keeps everything; a damaged lower-bound image is redone
    assert cli.main(["complete", str(holey_layout), "--checkpoint", str(out), "--out", str(comp),
                     "--lower-bound", "0.1", "--no-progress"]) == 0
    assert "4 kept from an earlier run" in capsys.readouterr().out
    damaged = sorted((comp / "lower_bound").glob("*.png"))[0]
    damaged.write_bytes(damaged.read_bytes()[:50])
    assert cli.main(["complete", str(holey_layout), "--checkpoint", str(out), "--out", str(comp),
                     "--lower-bound", "0.1", "--no-progress"]) == 0
    assert "1 redone (output damaged: 1)" in capsys.readouterr().out
    # the uncalibrated sigma into the same folder is refused (made differently)
    rc = cli.main(["complete", str(holey_layout), "--checkpoint", str(out), "--out", str(comp),
                   "--uncalibrated", "--no-progress"])
    assert rc == 2 and "made differently" in capsys.readouterr().err


def test_lower_bound_needs_a_calibration(tmp_path, tiny_model, holey_layout, capsys):
    rc = cli.main(["complete", str(holey_layout), "--checkpoint", str(tiny_model), "--out", str(tmp_path / "c"),
                   "--lower-bound", "0.1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "--lower-bound needs" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("argv, message", [
    (["--dist-bins", "0.1,0.05"], "increasing"),
    (["--depth-bins", "a,b"], "comma-separated numbers"),
    (["--keep-measured", "0"], "greater than 0"),
])
def test_calibrate_bad_options(tmp_path, tiny_model, holey_layout, capsys, argv, message):
    try:
        rc = cli.main(["calibrate", "--checkpoint", str(tiny_model), "--data", str(holey_layout),
                       "--out", str(tmp_path / "c.pt"), "--no-progress", *argv])
    except SystemExit as exc:  # refused by the parser
        rc = exc.code
    assert rc == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "c.pt").exists()


def test_calibrate_needs_ground_truth(tmp_path, tiny_model, teddy_path, capsys):
    rc = cli.main(["calibrate", "--checkpoint", str(tiny_model), "--data", str(teddy_path),
                   "--out", str(tmp_path / "c.pt"), "--max-frames", "1", "--no-progress"])
    assert rc == 2 and "ground-truth depth" in capsys.readouterr().err


def test_calibration_file_applied_to_its_checkpoint_only(tmp_path, tiny_model, holey_layout, capsys):
    out = tmp_path / "cal.json"
    rc = cli.main(["calibrate", "--checkpoint", str(tiny_model), "--data", str(holey_layout), "--out", str(out),
                   "--min-count", "20", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    cal = load_calibration(out)
    assert cal.info["checkpoint_sha256"] == file_sha256(tiny_model) and cal.bins == {}
    capsys.readouterr()
    comp = tmp_path / "completed"
    rc = cli.main(["complete", str(holey_layout), "--checkpoint", str(tiny_model), "--calibration", str(out),
                   "--out", str(comp), "--lower-bound", "0.2", "--no-progress"])
    assert rc == 0 and "calibrated sigma and lower bound at q = 0.2" in capsys.readouterr().out
    meta = yaml.safe_load((comp / "completion.yaml").read_text())
    assert meta["calibration"] == cal.fingerprint()
    # the same network without the calibration: sigma differs by the hole scale on hole pixels
    plain = tmp_path / "plain"
    assert cli.main(["complete", str(holey_layout), "--checkpoint", str(tiny_model), "--out", str(plain),
                     "--no-progress"]) == 0
    f_cal, f_plain = read_completion(comp)[1], read_completion(plain)[1]
    holes = ~(np.isfinite(f_cal.depth) & (f_cal.depth > 0))
    ratio = f_cal.extras["sigma"][holes] / f_plain.extras["sigma"][holes]
    assert np.median(ratio) == pytest.approx(cal.scales[1], rel=0.02)
    # another checkpoint (other bytes) is refused, naming the calibration file
    other = tmp_path / "other.pt"
    ck = load_checkpoint(tiny_model)
    ck.pop("model_config_obj", None), ck.pop("path", None)
    ck["metadata"] = {"note": "another"}
    save_checkpoint(other, ck)
    capsys.readouterr()
    rc = cli.main(["complete", str(holey_layout), "--checkpoint", str(other), "--calibration", str(out),
                   "--out", str(tmp_path / "c2"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "fitted for another checkpoint" in err and str(out) in err
    rc = cli.main(["complete", str(holey_layout), "--checkpoint", str(tiny_model), "--calibration", str(out),
                   "--uncalibrated", "--out", str(tmp_path / "c3"), "--no-progress"])
    assert rc == 2 and "contradict" in capsys.readouterr().err
