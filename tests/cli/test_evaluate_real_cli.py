"""``pdcmap evaluate-real`` on a tiny real-like layout (no ground truth), baselines only."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import pdcmap.cli as cli

from _eval_cli_helpers import MAP_ARGS, write_room_layout


@pytest.fixture(autouse=True)
def only_our_commands(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", ["evaluate-real"])


@pytest.fixture(scope="module")
def real_layout(tmp_path_factory):
    # Raw depth up to 2.2 m (the room is deeper), no ground truth.
    return write_room_layout(tmp_path_factory.mktemp("layout") / "room", n_frames=6, ground_truth=False)


def test_evaluate_real_writes_results_report_and_figures(tmp_path, real_layout, capsys):
    out = tmp_path / "real"
    args = ["evaluate-real", str(real_layout), "--range-cut", "1.8", "--transplant", "--holes", "blobs",
            "--map-modes", "range1.8m", "--method", "nearest", "--no-network", "--baselines", "nearest,telea",
            "--out", str(out), "--curve-every", "3", "--mesh-samples", "2000", *MAP_ARGS]
    assert cli.main(args) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "range1.8m:" in printed and "transplant:" in printed and "report:" in printed
    data = json.loads((out / "results.json").read_text())
    assert list(data["modes"]) == ["range1.8m", "transplant", "blobs"]
    assert set(data["completion"]) == {"nearest", "telea"}
    assert set(data["strategies"]) == {"R", "RC"} and data["map_mode"] == "range1.8m"
    assert data["modes"]["transplant"]["strategies"] is None  # not mapped
    assert data["settings"]["map_completion"] == "baseline:nearest"
    for name in ("report.md", "report.html", "figures/error_histograms.png", "figures/reliability.png",
                 "figures/cross_sections_range1.8m.png"):
        assert (out / name).is_file(), name
    # A second run with --resume reuses every finished part.
    assert cli.main([*args, "--resume"]) == 0
    again = json.loads((out / "results.json").read_text())
    assert again["modes"] == data["modes"]


def test_evaluate_real_bad_inputs_are_one_line_errors(tmp_path, real_layout, capsys):
    base = ["evaluate-real", str(real_layout), "--out", str(tmp_path / "o"), "--no-network", *MAP_ARGS]
    assert cli.main(base) == 2
    assert "give at least one hide mode" in capsys.readouterr().err
    assert cli.main([*base, "--range-cut", "5"]) == 2
    err = capsys.readouterr().err
    assert "no measurement lies beyond 5 m" in err and "deepest" in err
    assert cli.main([*base, "--range-cut", "1.8", "--completion", str(tmp_path)]) == 2
    assert "saw the hidden depth" in capsys.readouterr().err
    assert cli.main([*base, "--holes", "shadows"]) == 2
    assert "unknown hole shape" in capsys.readouterr().err
    assert cli.main([*base, "--range-cut", "1.8", "--map-modes", "transplant"]) == 2
    assert "not among the hide modes" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["tum", "ros1"])
def test_evaluate_real_reads_tum_folders_and_ros_bags(tmp_path, kind, capsys):
    """The same command on the other real layouts (depth 2.0-2.1 m, resp. 1.0-1.8 m)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
    if kind == "tum":
        from _readers_helpers import write_tum_folder

        seq, cut = write_tum_folder(tmp_path / "tum", n=4)["root"], "2.05"
    else:
        pytest.importorskip("rosbags")
        from test_rosbag import write_ros1_bag

        seq, cut = tmp_path / "seq.bag", "1.3"
        write_ros1_bag(seq, n=4)
    out = tmp_path / "out"
    rc = cli.main(["evaluate-real", str(seq), "--range-cut", cut, "--holes", "blobs", "--strategies", "R",
                   "--no-network", "--baselines", "nearest", "--out", str(out), "--mesh-samples", "500", *MAP_ARGS])
    assert rc == 0, capsys.readouterr().err
    data = json.loads((out / "results.json").read_text())
    assert data["completion"]["nearest"]["n_pixels"] > 0
    assert data["modes"]["blobs"]["completion"]["nearest"]["n_pixels"] > 0
    assert data["reference"]["free_m3"] > 0 and data["strategies"]["R"]["correct_free_m3"] > 0


def _tum_folder(root: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
    from _readers_helpers import write_tum_folder

    return write_tum_folder(root, n=4)["root"]


def test_evaluate_real_refuses_real_folders_it_cannot_score_and_leaves_no_output(tmp_path, capsys):
    """No poses, no valid depth, a cut beyond every depth: one line naming the problem,
    exit 2, and no output folder left behind."""
    no_poses = _tum_folder(tmp_path / "no_poses")
    (no_poses / "groundtruth.txt").unlink()
    empty = _tum_folder(tmp_path / "empty")
    for png in (empty / "depth").glob("*.png"):
        cv2.imwrite(str(png), np.zeros(cv2.imread(str(png), cv2.IMREAD_UNCHANGED).shape, np.uint16))
    shallow = _tum_folder(tmp_path / "shallow")  # depth 2.0-2.13 m
    cases = [(no_poses, "2.05", ["groundtruth.txt", "poses"]),
             (empty, "2.05", ["too little real depth"]),
             (shallow, "2.5", ["no measurement lies beyond 2.5 m", "deepest is 2.1"])]
    for seq, cut, words in cases:
        out = tmp_path / "out" / seq.name
        rc = cli.main(["evaluate-real", str(seq), "--range-cut", cut, "--strategies", "R", "--no-network",
                       "--baselines", "nearest", "--out", str(out), *MAP_ARGS])
        err = capsys.readouterr().err
        assert rc == 2, err
        assert all(w in err for w in words) and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert not out.exists()
    # Out-of-range numbers are refused by the parser, naming the option.
    for option, value in (("--range-cut", "0"), ("--range-cut", "nan"), ("--stride", "0"), ("--score-frames", "-1")):
        with pytest.raises(SystemExit):
            cli.main(["evaluate-real", str(shallow), "--range-cut", "2", option, value, "--out", str(tmp_path / "x")])
        assert f"argument {option}" in capsys.readouterr().err


def test_evaluate_real_scores_only_the_frames_given(tmp_path, real_layout, capsys):
    # --frames A:B keeps frames apart (e.g. from those a model was adapted on)
    out = tmp_path / "later"
    args = ["evaluate-real", str(real_layout), "--frames", "2:6", "--range-cut", "1.8", "--map-modes", "none",
            "--no-network", "--baselines", "nearest", "--out", str(out), *MAP_ARGS]
    assert cli.main(args) == 0, capsys.readouterr().err
    data = json.loads((out / "results.json").read_text())
    assert data["modes"]["range1.8m"]["hidden"]["frames"] == 4
