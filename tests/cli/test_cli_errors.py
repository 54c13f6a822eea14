"""Bad output paths and option values are one-line errors before any work; warnings for
map settings that are valid but surely not meant (issue 14, cases 6 and 8 and the
smaller items).

Unwritable and unreadable paths are in ``test_permissions.py`` (they need root's DAC
override dropped).
"""

from __future__ import annotations

import argparse
import json
import shutil

import numpy as np
import pytest
from PIL import Image

import pdcmap.cli as cli
from pdcmap.mapping import OccupancyMap

from _eval_cli_helpers import MAP_ARGS, write_room_layout


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    return write_room_layout(tmp_path_factory.mktemp("room") / "room", n_frames=4)


@pytest.fixture
def no_mapping(monkeypatch):
    """Fail the test if any frame is integrated into a map."""

    def integrate(self, *args, **kwargs):
        raise AssertionError("a frame was integrated: the error came too late")

    monkeypatch.setattr(OccupancyMap, "integrate", integrate)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ": error: " in err[0], err
    return err[0]


# ----------------------------------------------------------------------- output paths
@pytest.mark.parametrize("command", ["map", "evaluate", "discover", "complete", "synth", "eval-completion"])
def test_an_output_folder_that_is_a_file_is_refused_before_any_work(command, tmp_path, room, no_mapping, capsys):
    out = tmp_path / "taken"
    out.write_text("not a folder")
    argv = {
        "map": ["map", str(room), "--strategy", "R", *MAP_ARGS],
        "evaluate": ["evaluate", str(room), "--strategies", "R", *MAP_ARGS],
        "discover": ["discover", str(room), "--strategies", "R", *MAP_ARGS],
        "complete": ["complete", str(room), "--method", "ipbasic", "--no-progress"],
        "synth": ["synth", "--scene", "bedroom", "--frames", "1", "--size", "16x16", "--no-progress"],
        "eval-completion": ["eval-completion", str(room), "--no-network", "--baselines", "ipbasic"],
    }[command]
    assert cli.main(argv + ["--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert str(out) in line and "--out must be a folder, but a file of that name exists" in line
    assert out.read_text() == "not a folder"


def test_an_output_file_that_is_a_folder_is_refused(tmp_path, room, capsys):
    folder = tmp_path / "folder.png"
    folder.mkdir()
    for argv in (["show", str(room), "--out", str(folder)], ["export-onnx", "--out", str(folder)],
                 ["view", str(room), "--save", str(folder)]):
        assert cli.main(argv) == 2
        line = one_error_line(capsys)
        assert str(folder) in line and "must be a file name, but this is a folder" in line
    assert list(folder.iterdir()) == []


def test_an_output_below_a_file_is_refused(tmp_path, room, capsys):
    (tmp_path / "file").write_text("x")
    assert cli.main(["map", str(room), "--strategy", "R", "--out", str(tmp_path / "file" / "out"), *MAP_ARGS]) == 2
    assert f"{tmp_path / 'file'} is a file, not a folder" in one_error_line(capsys)


def test_failing_commands_leave_no_empty_output_folders(tmp_path, room, capsys):
    # No ground truth for evaluate: an error after the output folder was made.
    real = write_room_layout(tmp_path / "real", n_frames=3, ground_truth=False)
    out = tmp_path / "new" / "deeper" / "eval"
    assert cli.main(["evaluate", str(real), "--strategies", "R", "--out", str(out), *MAP_ARGS]) == 2
    assert "pdcmap discover" in one_error_line(capsys)
    assert not (tmp_path / "new").exists()
    # A completion too short for the sequence: found when the mapper starts.
    other = tmp_path / "other_comp"
    assert cli.main(["complete", str(real), "--method", "ipbasic", "--out", str(other), "--no-progress"]) == 0
    capsys.readouterr()
    out = tmp_path / "disc"
    assert cli.main(["discover", str(room), "--strategies", "R,RC", "--completion", str(other), "--out", str(out),
                     *MAP_ARGS]) == 2
    assert "3 completed frames" in one_error_line(capsys)
    assert not out.exists()
    # A folder that existed before stays, even empty.
    kept = tmp_path / "kept"
    kept.mkdir()
    assert cli.main(["evaluate", str(real), "--strategies", "R", "--out", str(kept), *MAP_ARGS]) == 2
    assert kept.is_dir()


# ----------------------------------------------------------------------- option values
BAD_OPTIONS = [
    (["map", "S", "--out", "O", "--origin", "nan", "0", "0"], "--origin", "finite"),
    (["map", "S", "--out", "O", "--origin", "0", "inf", "0"], "--origin", "finite"),
    (["map", "S", "--out", "O", "--voxel-size", "0"], "--voxel-size", "greater than 0"),
    (["map", "S", "--out", "O", "--voxel-size", "-0.1"], "--voxel-size", "greater than 0"),
    (["map", "S", "--out", "O", "--map-size", "nan"], "--map-size", "finite"),
    (["map", "S", "--out", "O", "--every", "-1"], "--every", "at least 0"),
    (["map", "S", "--out", "O", "--free-only-factor", "-1"], "--free-only-factor", "at least 0"),
    (["map", "S", "--out", "O", "--free-only-margin", "nan"], "--free-only-margin", "finite"),
    (["map", "S", "--out", "O", "--section-height", "inf"], "--section-height", "finite"),
    (["info", "S", "--stride", "0"], "--stride", "at least 1"),
    (["info", "S", "--max-frames", "0"], "--max-frames", "at least 1"),
    (["info", "S", "--tolerance", "-1"], "--tolerance", "at least 0"),
    (["show", "S", "--dpi", "0"], "--dpi", "at least 1"),
    (["show", "S", "--dpi", "100000"], "--dpi", "at most 1,000"),
    (["show", "S", "--cols", "0"], "--cols", "at least 1"),
    (["show", "S", "--max-depth", "-1"], "--max-depth", "greater than 0"),
    (["synth", "--scene", "bedroom", "--out", "O", "--frames", "1000000000000"], "--frames", "at most 1,000,000"),
    (["synth", "--scene", "bedroom", "--out", "O", "--frames", "0"], "--frames", "at least 1"),
    (["synth", "--scene", "bedroom", "--out", "O", "--seed", "-1"], "--seed", "at least 0"),
    (["synth", "--scene", "bedroom", "--out", "O", "--size", "100000x10"], "--size", "at most"),
    (["complete", "S", "--out", "O", "--batch-size", "0"], "--batch-size", "at least 1"),
    (["evaluate", "S", "--out", "O", "--curve-every", "0"], "--curve-every", "at least 1"),
    (["evaluate", "S", "--out", "O", "--frames", "0"], "--frames", "hold no frame"),
    (["evaluate", "S", "--out", "O", "--frames", "5:2"], "--frames", "hold no frame"),
    (["evaluate", "S", "--out", "O", "--mesh-samples", "0"], "--mesh-samples", "at least 1"),
    (["evaluate", "S", "--out", "O", "--section-frame", "-1"], "--section-frame", "at least 0"),
    (["discover", "S", "--out", "O", "--section-value", "nan"], "--section-value", "finite"),
    (["view", "S", "--map-every", "0"], "--map-every", "at least 1"),
    (["make-dataset", "O", "--workers", "0"], "--workers", "at least 1"),
    (["make-dataset", "O", "--train-scenes", "-1"], "--train-scenes", "at least 0"),
    (["eval-completion", "S", "--out", "O", "--max-pixels", "0"], "--max-pixels", "at least 1"),
    (["ablation", "--out", "O", "--width-scale", "0"], "--width-scale", "greater than 0"),
    (["export-onnx", "--out", "m.onnx", "--opset", "0"], "--opset", "at least 7"),
    (["export-onnx", "--out", "m.onnx", "--frame-size", "0x0"], "--frame-size", "at least 16x16"),
    (["demo", "--voxel-size", "0"], "--voxel-size", "greater than 0"),
    (["demo", "--frames", "1000000000000"], "--frames", "at most 1,000,000"),
]


@pytest.mark.parametrize("argv, option, problem", BAD_OPTIONS, ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_bad_option_values_are_refused_by_the_parser(argv, option, problem, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and problem in err and "Traceback" not in err


def test_every_numeric_option_is_range_checked():
    """No option of any command reads a bare int or float (which would take 0, -1,
    nan, inf and 1e12 alike): each names what it accepts."""
    parser = cli.build_parser()
    [sub] = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    bare = [f"{name} {'/'.join(action.option_strings) or action.dest}"
            for name, command in sub.choices.items() for action in command._actions
            if action.type in (int, float)]
    assert bare == []


def test_every_output_option_is_declared():
    """Each command's output folders and files are checked and guarded by main()."""
    parser = cli.build_parser()
    [sub] = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    undeclared = [f"{name} {action.dest}" for name, command in sub.choices.items() for action in command._actions
                  if action.dest in ("out", "save", "runs_dir", "out_dir")
                  and action.dest not in (command.get_default("outputs") or {})]
    # the training commands check their configuration's out_dir themselves
    assert undeclared == ["train out_dir", "train-residual out_dir"]


def test_free_only_factor_zero_turns_the_rule_off_and_the_report_says_so(tmp_path, room, capsys):
    out = tmp_path / "eval"
    rc = cli.main(["evaluate", str(room), "--strategies", "R,RC", "--method", "ipbasic", "--free-only-factor", "0",
                   "--mesh-samples", "500", "--out", str(out), *MAP_ARGS])
    assert rc == 0, capsys.readouterr().err
    results = json.loads((out / "results.json").read_text())
    assert results["settings"]["evaluation"]["fusion"]["free_only_factor"] == 0
    assert "free-space-only rule: off" in (out / "report.md").read_text()


def test_a_completion_of_the_whole_sequence_serves_its_first_frames(tmp_path, room, capsys):
    comp = tmp_path / "comp"
    assert cli.main(["complete", str(room), "--method", "ipbasic", "--out", str(comp), "--no-progress"]) == 0
    for command, more in (("evaluate", ["--mesh-samples", "500"]), ("discover", [])):
        out = tmp_path / command
        rc = cli.main([command, str(room), "--strategies", "R,RC", "--completion", str(comp), "--frames", "3",
                       "--out", str(out), *more, *MAP_ARGS])
        assert rc == 0, capsys.readouterr().err
        assert json.loads((out / "results.json").read_text())["frames"] == 3


def test_a_completion_of_other_frames_is_still_refused_with_frames(tmp_path, room, capsys):
    shifted = tmp_path / "shifted"
    shutil.copytree(room, shifted)
    for index in ("depth.txt", "rgb.txt", "depth_gt.txt", "groundtruth.txt"):
        lines = (shifted / index).read_text().splitlines()
        (shifted / index).write_text("\n".join(_shift(line) for line in lines) + "\n")
    for sub in ("depth", "rgb", "depth_gt"):
        for png in (shifted / sub).glob("*.png"):
            png.rename(png.with_name(f"{float(png.stem) + 1:.6f}.png"))
    comp = tmp_path / "comp"
    assert cli.main(["complete", str(shifted), "--method", "ipbasic", "--out", str(comp), "--no-progress"]) == 0
    capsys.readouterr()
    assert cli.main(["discover", str(room), "--strategies", "RC", "--completion", str(comp), "--frames", "2",
                     "--out", str(tmp_path / "d"), *MAP_ARGS]) == 2
    assert "belongs to another sequence" in one_error_line(capsys)


def _shift(line: str) -> str:
    """A TUM index or trajectory line with its timestamp (and file name) 1 s later."""
    if not line.strip() or line.startswith("#"):
        return line
    stamp, *rest = line.split()
    later = f"{float(stamp) + 1:.6f}"
    return " ".join([later, *(r.replace(stamp, later) for r in rest)])


def test_resuming_from_a_hand_edited_state_without_records_is_one_line(tmp_path, room, monkeypatch, capsys):
    out = tmp_path / "m"
    args = ["map", str(room), "--strategy", "R", "--every", "2", "--out", str(out), *MAP_ARGS]
    real = OccupancyMap.integrate
    calls = {"n": 0}

    def dying(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:  # during frame 2: the checkpoint holds frames 0-1
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(OccupancyMap, "integrate", dying)
    assert cli.main(args) == 130
    monkeypatch.setattr(OccupancyMap, "integrate", real)
    state_path = out / "checkpoint" / "state.json"
    state = json.loads(state_path.read_text())
    del state["records"]
    state_path.write_text(json.dumps(state))
    capsys.readouterr()
    assert cli.main(args + ["--resume"]) == 2
    line = one_error_line(capsys)
    assert str(state_path) in line and "no 'records'" in line and "start over" in line


# ----------------------------------------------------------------------- map settings
def test_a_map_smaller_than_its_minimum_cube_warns_with_the_actual_size(tmp_path, room, capsys):
    rc = cli.main(["map", str(room), "--strategy", "R", "--voxel-size", "0.5", "--map-size", "0.1",
                   "--out", str(tmp_path / "m"), "--no-progress"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "warning: the map cube is 8 m on a side, not 0.1 m (--map-size)" in err and "16 voxels of 0.5 m" in err


def test_a_map_left_empty_by_its_voxel_size_warns(tmp_path, room, capsys):
    rc = cli.main(["map", str(room), "--strategy", "R", "--voxel-size", "100", "--out", str(tmp_path / "m"),
                   "--no-progress"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "warning: the R map is empty after 4 frames" in err and "voxels of 100 m (--voxel-size)" in err
    rc = cli.main(["map", str(room), "--strategy", "R", "--out", str(tmp_path / "fine"), *MAP_ARGS])
    assert rc == 0 and "warning" not in capsys.readouterr().err


# ----------------------------------------------------------------------- smaller items
def test_info_on_dot_names_the_sequence_from_the_resolved_path(room, monkeypatch, capsys):
    monkeypatch.chdir(room)
    assert cli.main(["info", ".", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "room"
    monkeypatch.chdir(room / "depth")
    assert cli.main(["info", "..", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "room"


@pytest.mark.parametrize("suffix, pil_format", [(".jpg", "JPEG"), (".JPEG", "JPEG"), (".png", "PNG")])
def test_show_writes_the_format_its_suffix_names(suffix, pil_format, tmp_path, room, capsys):
    out = tmp_path / f"panel{suffix}"
    assert cli.main(["show", str(room), "--out", str(out)]) == 0
    with Image.open(out) as image:
        assert image.format == pil_format
        assert len(np.unique(np.asarray(image.convert("RGB")).reshape(-1, 3), axis=0)) > 100


def test_show_refuses_other_suffixes_before_drawing(tmp_path, room, capsys):
    assert cli.main(["show", str(room), "--out", str(tmp_path / "panel.bmp")]) == 2
    line = one_error_line(capsys)
    assert "panel.bmp" in line and ".png, .jpg, .jpeg" in line
    assert list(tmp_path.iterdir()) == []


def test_messages_name_the_flag_not_the_python_argument(tmp_path, capsys):
    out = tmp_path / "seq"
    args = ["synth", "--scene", "bedroom", "--frames", "1", "--size", "16x16", "--out", str(out), "--no-progress"]
    assert cli.main(args) == 0
    assert cli.main(args) == 2
    line = one_error_line(capsys)
    assert "use --overwrite" in line and "pass overwrite" not in line
