"""Unwritable outputs and unreadable inputs give one-line errors naming the path.

The tests run as root, whose DAC override capabilities ignore file permissions; each
test therefore runs its commands in one subprocess with those capabilities dropped
(``setpriv``), where ``chmod`` means what it says. The subprocess calls
:func:`pdcmap.cli.main` once per command line and reports the exit status and the
standard error of each as JSON.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from _eval_cli_helpers import MAP_ARGS, write_room_layout

ROOT = Path(__file__).resolve().parents[2]
DROP_CAPS = ["setpriv", "--bounding-set=-dac_override,-dac_read_search",
             "--inh-caps=-dac_override,-dac_read_search"]

# Runs each command line of argv[1] (a JSON list) through pdcmap's CLI.
RUNNER = """
import contextlib, io, json, sys
from pdcmap import cli
results = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:
            rc = exc.code
        except BaseException as exc:
            rc = "traceback: " + type(exc).__name__ + ": " + str(exc)
    results.append({"rc": rc, "err": err.getvalue()})
print(json.dumps(results))
"""


@pytest.fixture(scope="module")
def without_dac_override():
    """Run command lines as root without the permission-overriding capabilities."""
    if shutil.which("setpriv") is None:
        pytest.skip("setpriv (util-linux) is not installed: cannot drop root's DAC override to test permissions")
    probe = subprocess.run([*DROP_CAPS, "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"setpriv cannot drop capabilities here: {probe.stderr.strip()}")

    def run(command_lines: list[list[str]]) -> list[dict]:
        proc = subprocess.run([*DROP_CAPS, sys.executable, "-c", RUNNER, json.dumps(command_lines)],
                              cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout.strip().splitlines()[-1])

    return run


@pytest.fixture(scope="module")
def room(tmp_path_factory) -> Path:
    return write_room_layout(tmp_path_factory.mktemp("room") / "room", n_frames=4)


def assert_one_line_error(result: dict, *words: str) -> None:
    assert result["rc"] == 2, result
    lines = result["err"].strip().splitlines()
    assert len(lines) == 1 and ": error: " in lines[0], result
    for word in words:
        assert word in lines[0], (word, result)


def test_every_writing_command_refuses_an_unwritable_output_before_working(tmp_path, room, without_dac_override):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    seq, out = str(room), str(locked / "out")
    commands = {
        "synth": ["synth", "--scene", "bedroom", "--frames", "1", "--size", "16x16", "--out", out],
        "complete": ["complete", seq, "--method", "ipbasic", "--out", out, "--no-progress"],
        "map": ["map", seq, "--strategy", "R", "--out", out, *MAP_ARGS],
        "evaluate": ["evaluate", seq, "--strategies", "R", "--out", out, *MAP_ARGS],
        "discover": ["discover", seq, "--strategies", "R", "--out", out, *MAP_ARGS],
        "show": ["show", seq, "--out", str(locked / "panel.png")],
        "export-onnx": ["export-onnx", "--out", str(locked / "model.onnx")],
        "make-dataset": ["make-dataset", out, "--train-scenes", "1", "--val-scenes", "0", "--test-scenes", "0",
                         "--frames", "1", "--size", "16x16", "--no-progress"],
        "train": ["train", "--config", str(ROOT / "pdcmap" / "configs" / "default.yaml"), "--out-dir", out],
        "train-residual": ["train-residual", "--config", str(ROOT / "pdcmap" / "configs" / "residual.yaml"),
                           "--out-dir", out],
        "eval-completion": ["eval-completion", seq, "--no-network", "--baselines", "ipbasic", "--out", out],
        "ablation": ["ablation", seq, "--out", out],
        "demo": ["demo", "--out", out],
        "view": ["view", seq, "--save", str(locked / "rec.rrd")],
    }
    results = dict(zip(commands, without_dac_override(list(commands.values()))))
    for name, result in results.items():
        assert_one_line_error(result, "permission denied", str(locked))
    assert "--out" in results["map"]["err"] and "--save" in results["view"]["err"]
    assert "--out-dir" in results["train"]["err"]
    assert list(locked.iterdir()) == []


def test_a_missing_output_folder_under_an_unwritable_one_is_refused(tmp_path, room, without_dac_override):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    [result] = without_dac_override([["map", str(room), "--strategy", "R", "--out", str(locked / "a" / "b"),
                                      *MAP_ARGS]])
    assert_one_line_error(result, "permission denied", "cannot create folders in", str(locked))


def test_unreadable_sequence_files_and_folders_are_clear_errors(tmp_path, room, without_dac_override):
    cases = {}
    for name, victim in (("intrinsics", "intrinsics.txt"), ("depth_index", "depth.txt"),
                         ("poses", "groundtruth.txt"), ("depth_folder", "depth"), ("folder", ".")):
        seq = tmp_path / name
        shutil.copytree(room, seq)
        target = (seq / victim).resolve()
        cases[name] = (seq, target)
    lazy = tmp_path / "lazy"  # one depth image unreadable: found when the frame is read
    shutil.copytree(room, lazy)
    png = sorted((lazy / "depth").glob("*.png"))[1]
    gt_folder = tmp_path / "gt_folder"  # the ground-truth depth folder unreadable
    shutil.copytree(room, gt_folder)
    for _, target in cases.values():
        target.chmod(0)
    png.chmod(0)
    (gt_folder / "depth_gt").chmod(0)

    lines = [["info", str(seq)] for seq, _ in cases.values()]
    lines += [["info", str(lazy)], ["map", str(lazy), "--strategy", "R", "--out", str(tmp_path / "m"), *MAP_ARGS],
              ["info", str(gt_folder)]]
    results = without_dac_override(lines)
    for (name, (seq, target)), result in zip(cases.items(), results):
        assert_one_line_error(result, "permission denied", str(target))
    assert_one_line_error(results[-3], "permission denied", str(png))
    assert_one_line_error(results[-2], "permission denied", str(png))
    assert_one_line_error(results[-1], "permission denied", str(gt_folder / "depth_gt"))
