"""``pdcmap map``, ``evaluate``, ``discover``, ``view`` and ``demo`` on tiny sequences.

Completion uses the classical IP-Basic baseline (``--method ipbasic``), so no trained
model is needed.
"""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

import pdcmap.cli as cli
from pdcmap.mapping import OccupancyMap

from _eval_cli_helpers import MAP_ARGS, write_room_layout


@pytest.fixture(autouse=True)
def only_our_commands(monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", ["complete", "map", "evaluate", "discover", "view", "demo"])


@pytest.fixture(scope="module")
def room_layout(tmp_path_factory):
    return write_room_layout(tmp_path_factory.mktemp("layout") / "room", n_frames=6)


def same_state(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(
        np.array_equal(sa[k], sb[k]) if isinstance(sa[k], np.ndarray) else sa[k] == sb[k] for k in sa)


def test_map_writes_map_mesh_sections_and_csv(tmp_path, room_layout, capsys):
    out = tmp_path / "out"
    rc = cli.main(["map", str(room_layout), "--strategy", "RC", "--method", "ipbasic", "--out", str(out),
                   "--every", "2", *MAP_ARGS])
    assert rc == 0, capsys.readouterr().err
    assert "RC: 6 frames" in capsys.readouterr().out
    for name in ("map.pdcmap", "map_mesh.ply", "map_section_z.png", "map_section_x.png",
                 "map_section_y.png", "frames.csv"):
        assert (out / name).is_file(), name
    m = OccupancyMap.load(out / "map.pdcmap")
    assert m.frames_integrated == 6 and m.voxel_size == pytest.approx(0.1)
    with open(out / "frames.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and float(rows[-1]["free_m3"]) == pytest.approx(m.free_volume(0.0004))


def test_killed_map_run_resumes_to_the_same_map(tmp_path, room_layout, monkeypatch, capsys):
    args = ["map", str(room_layout), "--strategy", "RC-maxdepth", "--every", "2", *MAP_ARGS]
    assert cli.main(args + ["--out", str(tmp_path / "full")]) == 0
    real = OccupancyMap.integrate
    calls = {"n": 0}

    def dying(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 4:  # during frame 3: the last checkpoint holds frames 0-1
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(OccupancyMap, "integrate", dying)
    assert cli.main(args + ["--out", str(tmp_path / "cut")]) == 130
    monkeypatch.setattr(OccupancyMap, "integrate", real)
    assert not (tmp_path / "cut" / "map.pdcmap").exists()
    capsys.readouterr()
    assert cli.main(args + ["--out", str(tmp_path / "cut"), "--resume"]) == 0
    assert "resumed at frame 2" in capsys.readouterr().out
    assert same_state(OccupancyMap.load(tmp_path / "full" / "map.pdcmap"),
                      OccupancyMap.load(tmp_path / "cut" / "map.pdcmap"))
    assert (tmp_path / "full" / "frames.csv").read_text().count("\n") == \
        (tmp_path / "cut" / "frames.csv").read_text().count("\n")


def test_map_bad_inputs_are_one_line_errors(tmp_path, room_layout, capsys):
    # No poses.
    no_poses = tmp_path / "no_poses"
    shutil.copytree(room_layout, no_poses)
    (no_poses / "groundtruth.txt").unlink()
    assert cli.main(["map", str(no_poses), "--strategy", "R", "--out", str(tmp_path / "o1"), *MAP_ARGS]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "groundtruth" in err and "Traceback" not in err

    # A completion of only the first 4 frames.
    short = write_room_layout(tmp_path / "short", n_frames=4)
    comp = tmp_path / "comp_short"
    assert cli.main(["complete", str(short), "--out", str(comp), "--method", "ipbasic", "--no-progress"]) == 0
    capsys.readouterr()
    assert cli.main(["map", str(room_layout), "--strategy", "RC", "--completion", str(comp),
                     "--out", str(tmp_path / "o2"), *MAP_ARGS]) == 2
    err = capsys.readouterr().err
    assert "4 completed frames" in err and "6" in err

    # A completion of another resolution (same frames, images halved).
    import cv2

    from pdcmap.data.layout import LayoutWriter, read_layout

    src = read_layout(room_layout)
    half = tmp_path / "half"
    with LayoutWriter(half, src.intrinsics.scaled(20, 15), depth_scale=2000.0) as w:
        for i in range(len(src)):
            f = src[i]
            f.rgb = cv2.resize(f.rgb, (20, 15), interpolation=cv2.INTER_AREA)
            f.depth = cv2.resize(f.depth, (20, 15), interpolation=cv2.INTER_NEAREST)
            f.depth_gt = cv2.resize(f.depth_gt, (20, 15), interpolation=cv2.INTER_NEAREST)
            f.intrinsics = src.intrinsics.scaled(20, 15)
            w.write(f)
    comp_half = tmp_path / "comp_half"
    assert cli.main(["complete", str(half), "--out", str(comp_half), "--method", "ipbasic", "--no-progress"]) == 0
    capsys.readouterr()
    assert cli.main(["map", str(room_layout), "--strategy", "C", "--completion", str(comp_half),
                     "--out", str(tmp_path / "o3"), *MAP_ARGS]) == 2
    err = capsys.readouterr().err
    assert "20x15" in err and "40x30" in err

    # An unknown strategy.
    assert cli.main(["map", str(room_layout), "--strategy", "RX", "--out", str(tmp_path / "o4"), *MAP_ARGS]) == 2
    assert "unknown fusion strategy" in capsys.readouterr().err


def test_evaluate_writes_results_and_report(tmp_path, room_layout, capsys):
    out = tmp_path / "eval"
    rc = cli.main(["evaluate", str(room_layout), "--strategies", "R,C,RC-quadratic,RC-maxdepth,RC",
                   "--method", "ipbasic", "--out", str(out), "--curve-every", "2", "--mesh-samples", "2000",
                   *MAP_ARGS])
    assert rc == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "report:" in printed and "RC-maxdepth" in printed
    results = json.loads((out / "results.json").read_text())
    assert results["frames"] == 6
    assert list(results["strategies"]) == ["R", "C", "RC-quadratic", "RC-maxdepth", "RC"]
    for e in results["strategies"].values():
        assert e["correct_free_m3"] >= 0 and e["incorrect_free_m3"] >= 0
    s = results["strategies"]
    # IP-Basic's heuristic sigma exceeds 2x the quadratic sigma nearly everywhere, so C
    # (completed depth only) integrates free space only and has no surface to mesh.
    assert s["C"]["occupied_m3"] == 0 and s["C"]["mesh_accuracy_m"] is None
    for name in ("R", "RC-maxdepth", "RC"):
        assert s[name]["mesh_accuracy_m"] > 0 and s[name]["scene_mesh_accuracy_m"] > 0
    assert s["RC"]["correct_free_m3"] > s["R"]["correct_free_m3"]
    for name in ("report.md", "report.html", "figures/free_space_curves.png", "figures/cross_sections.png"):
        assert (out / name).is_file(), name


def test_evaluate_on_a_sequence_without_ground_truth_is_an_error(tmp_path, capsys):
    real = write_room_layout(tmp_path / "real", n_frames=3, ground_truth=False)
    assert cli.main(["evaluate", str(real), "--strategies", "R", "--out", str(tmp_path / "e"), *MAP_ARGS]) == 2
    assert "pdcmap discover" in capsys.readouterr().err


def test_discover_reports_free_space_at_quarters(tmp_path, capsys):
    real = write_room_layout(tmp_path / "real", n_frames=4, ground_truth=False)
    out = tmp_path / "disc"
    rc = cli.main(["discover", str(real), "--strategies", "R,RC", "--method", "ipbasic", "--out", str(out),
                   *MAP_ARGS])
    assert rc == 0, capsys.readouterr().err
    results = json.loads((out / "results.json").read_text())
    for name in ("R", "RC"):
        assert set(results["strategies"][name]["free_m3_at"]) == {"25", "50", "75", "100"}
    assert results["strategies"]["RC"]["free_m3_at"]["100"] > results["strategies"]["R"]["free_m3_at"]["100"]
    assert (out / "report.html").is_file() and (out / "figures" / "cross_sections.png").is_file()


def test_view_saves_a_recording(tmp_path, room_layout, capsys):
    pytest.importorskip("rerun")
    rrd = tmp_path / "view.rrd"
    rc = cli.main(["view", str(room_layout), "--strategy", "RC", "--method", "ipbasic", "--save", str(rrd),
                   "--frames", "3", *MAP_ARGS])
    assert rc == 0, capsys.readouterr().err
    assert rrd.is_file() and b"images/sigma" in rrd.read_bytes()


def test_demo_without_a_model_says_so(tmp_path, capsys):
    rc = cli.main(["demo", "--out", str(tmp_path / "demo"), "--checkpoint", str(tmp_path / "missing.pt")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "missing.pt" in err and "model is missing" in err
