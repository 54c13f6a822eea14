"""``pdcmap complete`` and ``pdcmap eval-completion`` with a baseline (no trained model needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pdcmap.cli as cli
from pdcmap.completion.completed_io import read_completion
from pdcmap.data.layout import read_layout


@pytest.fixture(autouse=True)
def only_completion_commands(monkeypatch):
    # Build the parser from these two commands only, so the test does not depend on others.
    monkeypatch.setattr(cli, "COMMANDS", ["complete", "eval-completion", "show"])


def test_complete_cli_writes_a_readable_completion(tmp_path, holey_layout, capsys):
    out = tmp_path / "completed"
    rc = cli.main(["complete", str(holey_layout), "--out", str(out), "--method", "ipbasic",
                   "--batch-size", "2", "--no-progress"])
    assert rc == 0
    assert "completed 4 frames with ipbasic" in capsys.readouterr().out
    comp = read_completion(out)
    source = read_layout(holey_layout)
    comp.check_matches(source)
    frame = comp[0]
    assert np.all(frame.extras["depth_completed"] > 0)
    assert np.all(np.isfinite(frame.extras["sigma"]))
    assert len(read_layout(out)) == 4  # the folder is itself a readable sequence
    # Running again resumes: nothing left to compute.
    assert cli.main(["complete", str(holey_layout), "--out", str(out), "--method", "ipbasic",
                     "--no-progress"]) == 0
    assert "4 kept from an earlier run" in capsys.readouterr().out
    # A truncated image is computed again, and the run says so.
    damaged = sorted((out / "depth_completed").glob("*.png"))[2]
    damaged.write_bytes(damaged.read_bytes()[:100])
    assert cli.main(["complete", str(holey_layout), "--out", str(out), "--method", "ipbasic",
                     "--no-progress"]) == 0
    assert "3 kept from an earlier run; 1 redone (output damaged: 1)" in capsys.readouterr().out
    assert read_completion(out).load_completion(2)[0].shape == (48, 64)
    # Another method into the same folder is a one-line error, not a traceback.
    rc = cli.main(["complete", str(holey_layout), "--out", str(out), "--method", "telea", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "made differently" in err and "--overwrite" in err


def test_complete_cli_bad_options(tmp_path, holey_layout, capsys):
    rc = cli.main(["complete", str(holey_layout), "--out", str(tmp_path / "x"), "--method", "magic"])
    assert rc == 2 and "unknown completion method 'magic'" in capsys.readouterr().err
    rc = cli.main(["complete", str(holey_layout), "--out", str(tmp_path / "x"), "--method", "telea",
                   "--checkpoint", "model.pt"])
    assert rc == 2 and "--checkpoint applies to the network only" in capsys.readouterr().err
    rc = cli.main(["complete", str(tmp_path / "missing"), "--out", str(tmp_path / "x"), "--method", "telea"])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_eval_completion_cli_baselines(tmp_path, holey_layout, capsys):
    out = tmp_path / "eval"
    rc = cli.main(["eval-completion", str(holey_layout), "--no-network", "--baselines", "ipbasic,telea",
                   "--out", str(out), "--no-progress", "--no-plots"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "| ipbasic |" in printed and "| telea |" in printed
    data = json.loads((out / "results.json").read_text())
    assert set(data["methods"]) == {"ipbasic", "telea"}
    assert data["methods"]["telea"]["holes"]["n_pixels"] > 0
    assert not (out / "sparsification_telea_holes.png").exists()  # --no-plots (plots: test_evaluate)
    rc = cli.main(["eval-completion", str(holey_layout), "--no-network", "--baselines", "none",
                   "--out", str(out)])
    assert rc == 2 and "nothing to evaluate" in capsys.readouterr().err


@pytest.fixture
def tiny_checkpoint(tmp_path):
    """An untrained, very small model checkpoint (exercises the network path only)."""
    import torch

    from pdcmap.completion.checkpoint import make_checkpoint, save_checkpoint
    from pdcmap.completion.config import ModelConfig
    from pdcmap.completion.networks import build_networks

    torch.manual_seed(0)
    config = ModelConfig(width=4, normals_width=4, boundary_width=4, bc_width=4, image_width=64)
    return save_checkpoint(tmp_path / "tiny.pt", make_checkpoint("model", config, build_networks(config)))


def test_complete_and_eval_with_a_checkpoint(tmp_path, holey_layout, tiny_checkpoint, capsys):
    out = tmp_path / "completed"
    assert cli.main(["complete", str(holey_layout), "--out", str(out), "--checkpoint", str(tiny_checkpoint),
                     "--batch-size", "3", "--no-progress", "--no-copy"]) == 0
    comp = read_completion(out)
    assert comp.method == "network" and comp.meta["checkpoint"] == str(tiny_checkpoint.resolve())
    depth, sigma = comp.load_completion(3)
    assert depth.shape == (48, 64) and np.all(sigma > 0)
    assert comp[3].depth_gt is not None  # without a copy, frames come from the source named in the folder
    assert cli.main(["eval-completion", str(holey_layout), "--checkpoint", f"tiny={tiny_checkpoint}",
                     "--baselines", "telea", "--out", str(tmp_path / "eval"), "--no-progress",
                     "--no-plots"]) == 0
    data = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert set(data["methods"]) == {"tiny", "telea"}
    capsys.readouterr()
    rc = cli.main(["complete", str(holey_layout), "--out", str(tmp_path / "x"),
                   "--checkpoint", str(tmp_path / "missing.pt")])
    assert rc == 2 and "missing.pt" in capsys.readouterr().err


def test_complete_refuses_a_corrupt_checkpoint(tmp_path, holey_layout, tiny_checkpoint, capsys):
    data = bytearray(tiny_checkpoint.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(b ^ 0xFF for b in data[middle:middle + 64])
    flipped = tmp_path / "flipped.pt"
    flipped.write_bytes(bytes(data))
    out = tmp_path / "o"
    rc = cli.main(["complete", str(holey_layout), "--out", str(out), "--checkpoint", str(flipped),
                   "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "flipped.pt" in err and "corrupt" in err
    assert not (out / "depth_completed").exists()


def test_show_draws_the_completion_panel(tmp_path, holey_layout, capsys):
    png = tmp_path / "live.png"
    assert cli.main(["show", str(holey_layout), "--frame", "1", "--method", "telea", "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    out = tmp_path / "completed"
    assert cli.main(["complete", str(holey_layout), "--out", str(out), "--method", "ipbasic",
                     "--no-progress"]) == 0
    png = tmp_path / "folder.png"
    assert cli.main(["show", str(out), "--frame", "-1", "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000
