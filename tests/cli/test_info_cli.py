"""``pdcmap info DIR`` end to end through the CLI entry point."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import pdcmap.cli as cli
from pdcmap.data.frame import HOLE_MATERIAL, HOLE_RANGE, Frame, Intrinsics
from pdcmap.data.layout import write_layout

K = Intrinsics(fx=55.0, fy=55.0, cx=31.5, cy=23.5, width=64, height=48)


@pytest.fixture
def only_info(monkeypatch):
    """Build the parser with just this command, so the test does not depend on the others."""
    assert "info" in cli.COMMANDS
    monkeypatch.setattr(cli, "COMMANDS", ["info"])


@pytest.fixture
def synthetic_layout(tmp_path):
    frames = []
    for i in range(3):
        depth = np.full((48, 64), 2.0 + i, np.float32)
        holes = np.zeros((48, 64), np.uint8)
        depth[:, :16], holes[:, :16] = 0.0, HOLE_RANGE  # 25 %
        depth[:12, 16:], holes[:12, 16:] = 0.0, HOLE_MATERIAL  # 18.75 %
        T = np.eye(4)
        T[2, 3] = 0.4 * i
        frames.append(Frame(rgb=np.zeros((48, 64, 3), np.uint8), depth=depth, T_WC=T, timestamp=i / 30.0,
                            intrinsics=K, depth_gt=np.full((48, 64), 2.0, np.float32), hole_cause=holes))
    write_layout(tmp_path / "synth", frames, K, depth_scale=2000.0)
    return tmp_path / "synth"


def test_info_on_a_synthetic_layout(only_info, synthetic_layout, capsys):
    assert cli.main(["info", str(synthetic_layout)]) == 0
    out = capsys.readouterr().out
    assert "frames          3" in out
    assert "64 x 48" in out and "fx 55.00" in out
    assert "valid depth     56.2 %" in out
    assert "trajectory      0.80 m" in out
    assert "range" in out and "25.0 %" in out and "material" in out and "18.8 %" in out


def test_info_json(only_info, synthetic_layout, capsys):
    assert cli.main(["info", str(synthetic_layout), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["frames"] == 3 and data["kind"] == "LayoutSequence"
    assert data["invalid_by_cause"]["range"] == pytest.approx(0.25)
    assert data["depth_min"] == pytest.approx(2.0) and data["depth_max"] == pytest.approx(4.0)


def test_info_on_teddy(only_info, teddy_path, capsys):
    assert cli.main(["info", str(teddy_path), "--stride", "10"]) == 0
    out = capsys.readouterr().out
    assert "frames          95 (10 read for the statistics)" in out
    assert "fx 535.40" in out and "TumSequence" in out


def test_bad_input_is_one_line_and_exit_status_2(only_info, synthetic_layout, capsys):
    victim = sorted((synthetic_layout / "depth").glob("*.png"))[0]
    cv2.imwrite(str(victim), np.zeros((48, 64), np.uint8))  # an 8-bit depth image
    assert cli.main(["info", str(synthetic_layout)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("pdcmap info: error:") and victim.name in err and "8-bit" in err


def test_warnings_are_printed_plainly(only_info, synthetic_layout, capsys):
    gt = synthetic_layout / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    gt.write_text("\n".join(lines[:-1]) + "\n")  # the last frame loses its pose
    assert cli.main(["info", str(synthetic_layout)]) == 0
    captured = capsys.readouterr()
    assert "pdcmap info: warning:" in captured.err and "no pose" in captured.err
    assert "skipped         1 frame(s) without a pose" in captured.out
    assert "frames          2" in captured.out


def test_numbas_threading_layer_notice_is_not_shown(only_info, synthetic_layout, capsys, monkeypatch):
    import warnings

    import pdcmap.cli.info as info_cli

    real = info_cli.run

    def noisy(args):
        warnings.warn("The TBB threading layer requires TBB version 2021 update 6 or later", UserWarning)
        warnings.warn("a warning of ours", UserWarning)
        return real(args)

    monkeypatch.setattr(info_cli, "run", noisy)
    assert cli.main(["info", str(synthetic_layout)]) == 0
    err = capsys.readouterr().err
    assert "a warning of ours" in err and "TBB" not in err


def test_missing_directory(only_info, tmp_path, capsys):
    assert cli.main(["info", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_info_on_a_completion_folder_says_what_it_holds(synthetic_layout, tmp_path, capsys):
    """A ``pdcmap complete`` folder (with its copy of the frames) is summarised as a
    sequence plus what the completion holds: method, frames, the beyond-range probability."""
    out = tmp_path / "comp"
    assert cli.main(["complete", str(synthetic_layout), "--out", str(out), "--method", "nearest",
                     "--no-range-floor", "--no-progress"]) == 0
    capsys.readouterr()
    assert cli.main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "frames          3" in text
    assert "completion      nearest; 3 frames; no beyond-range probability (maps run the classifier)" in text
    assert cli.main(["info", str(out), "--json"]) == 0
    described = json.loads(capsys.readouterr().out)["completion"]
    assert described == {"method": "nearest", "checkpoint": None, "frames": 3, "finished": True,
                         "calibrated": False, "lower_bound_q": None, "beyond_range_classifier": None}
    assert cli.main(["info", str(synthetic_layout), "--json"]) == 0
    assert "completion" not in json.loads(capsys.readouterr().out)
    assert cli.main(["complete", str(synthetic_layout), "--out", str(out), "--method", "nearest", "--overwrite",
                     "--no-progress"]) == 0  # the shipped classifier, on the shipped model
    capsys.readouterr()
    assert cli.main(["info", str(out)]) == 0
    assert "nearest; 3 frames; beyond-range probability of classifier default" in capsys.readouterr().out
