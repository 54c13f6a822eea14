"""The protocol's derived numbers equal their formulas on real (small) runs.

Numbers are read from what the commands write (``results.json``, ``curves.csv``,
``frames.csv``, ``maps/``) and checked against their definitions (DESIGN.md §3.7 and the
docstrings of :mod:`pdcmap.evaluation.protocol`), not against a previous run.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from pdcmap.evaluation.mesh_accuracy import mesh_accuracy, read_mesh
from pdcmap.evaluation.protocol import EvaluationConfig, discover, evaluate
from pdcmap.mapping import OccupancyMap

from _eval_scene import OracleCompletion, map_config, room_mesh, room_sequence

STRATEGIES = ["R", "C", "RC-maxdepth", "RC"]
MESH_SAMPLES = 4000


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    out = tmp_path_factory.mktemp("numbers")
    # Raw depth stops at 2.2 m in a 5 x 3 m room (and has holes): R's mesh misses the far
    # walls the reference mesh has. The completion is the truth plus 2 cm noise.
    config = EvaluationConfig(strategies=STRATEGIES, curve_every=2, mesh_samples=MESH_SAMPLES, seed=4)
    evaluate(room_sequence(6), map_config(), out, completion=OracleCompletion(sigma=0.02, noise=0.02),
             config=config, scene_mesh=room_mesh(), progress=False)
    return out, json.loads((out / "results.json").read_text())


def test_incorrect_share_and_correct_vs_r_are_their_formulas(evaluated):
    _, results = evaluated
    s = results["strategies"]
    r_correct = s["R"]["correct_free_m3"]
    assert r_correct > 0
    for name in STRATEGIES:
        e = s[name]
        assert e["correct_free_m3"] > 0
        assert e["incorrect_share"] == pytest.approx(e["incorrect_free_m3"] / e["correct_free_m3"], rel=1e-12)
        assert e["correct_vs_R"] == pytest.approx(e["correct_free_m3"] / r_correct, rel=1e-12)
    assert s["R"]["correct_vs_R"] == 1.0
    assert s["RC"]["correct_vs_R"] > 1.0  # completion adds correct free space: a ratio, not a share
    assert s["RC-maxdepth"]["incorrect_share"] > 0.01  # holes filled with 8 m carve through walls


def test_final_numbers_are_the_last_curve_point(evaluated):
    _, results = evaluated
    curves = results["curves"]
    assert curves["frames"] == [1, 3, 5]  # every 2nd frame, 0-based, and the last
    assert results["reference"]["free_m3"] == curves["reference_free_m3"][-1]
    for name in STRATEGIES:
        assert results["strategies"][name]["correct_free_m3"] == curves[name]["correct_free_m3"][-1]
        assert results["strategies"][name]["incorrect_free_m3"] == curves[name]["incorrect_free_m3"][-1]


def test_curves_csv_equals_the_results_curves(evaluated):
    out, results = evaluated
    curves = results["curves"]
    with open(out / "curves.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    expected_columns = ["frame", "reference_free_m3"]
    for name in STRATEGIES:
        expected_columns += [f"{name}_correct_free_m3", f"{name}_incorrect_free_m3"]
    assert list(rows[0]) == expected_columns
    assert [int(r["frame"]) for r in rows] == curves["frames"]
    # The CSV keeps 6 decimals (m^3): equal to within half a unit of the last one.
    np.testing.assert_allclose([float(r["reference_free_m3"]) for r in rows], curves["reference_free_m3"],
                               rtol=0, atol=5e-7)
    for name in STRATEGIES:
        for kind in ("correct_free_m3", "incorrect_free_m3"):
            np.testing.assert_allclose([float(r[f"{name}_{kind}"]) for r in rows], curves[name][kind],
                                       rtol=0, atol=5e-7, err_msg=f"{name} {kind}")
    assert any(v > 1.0 for v in curves["reference_free_m3"])  # real volumes, not all zeros


def test_mesh_accuracy_is_measured_from_the_reference_mesh(evaluated):
    out, results = evaluated
    ref = read_mesh(out / "maps" / "reference.ply")
    r_mesh = read_mesh(out / "maps" / "R.ply")
    seed = 4  # the evaluation's seed
    ref_to_r = mesh_accuracy(ref, r_mesh, MESH_SAMPLES, seed)
    r_to_ref = mesh_accuracy(r_mesh, ref, MESH_SAMPLES, seed)
    # R's mesh is (about) a subset of the reference's: from the reference, the walls R
    # never saw are far from R's mesh; from R, every point lies on the reference.
    assert ref_to_r > 2 * r_to_ref
    entry = results["strategies"]["R"]
    assert entry["mesh_accuracy_m"] == pytest.approx(ref_to_r, rel=1e-3)  # DESIGN §3.7's direction
    assert entry["mesh_accuracy_eval_to_ref_m"] == pytest.approx(r_to_ref, rel=1e-3)
    # Against the true scene the direction is the other one (the room has surfaces no
    # camera saw): from the strategy's mesh to the scene.
    scene = room_mesh()
    r_to_scene = mesh_accuracy(r_mesh, scene, MESH_SAMPLES, seed)
    scene_to_r = mesh_accuracy(scene, r_mesh, MESH_SAMPLES, seed)
    assert scene_to_r > 2 * r_to_scene
    assert entry["scene_mesh_accuracy_m"] == pytest.approx(r_to_scene, rel=1e-3)
    assert results["reference"]["scene_mesh_accuracy_m"] == pytest.approx(
        mesh_accuracy(ref, scene, MESH_SAMPLES, seed), rel=1e-3)


@pytest.fixture(scope="module")
def discovered(tmp_path_factory):
    out = tmp_path_factory.mktemp("discover")
    config = EvaluationConfig(strategies=["R", "RC"], curve_every=3)
    discover(room_sequence(8), map_config(), out, completion=OracleCompletion(), config=config, progress=False)
    return out, json.loads((out / "results.json").read_text())


def test_discover_ratios_are_their_formula(discovered):
    _, results = discovered
    # 8 frames: p % of the sequence is integrated after frame ceil(p / 100 * 8) - 1.
    assert results["frames_at"] == {"25": 1, "50": 3, "75": 5, "100": 7}
    r_at = results["strategies"]["R"]["free_m3_at"]
    for name in ("R", "RC"):
        entry = results["strategies"][name]
        assert list(entry["ratio_vs_R_at"]) == ["25", "50", "75", "100"]
        for p, v in entry["free_m3_at"].items():
            assert r_at[p] > 0
            assert entry["ratio_vs_R_at"][p] == pytest.approx(v / r_at[p], rel=1e-12), (name, p)
    assert all(r == 1.0 for r in results["strategies"]["R"]["ratio_vs_R_at"].values())
    assert results["strategies"]["RC"]["ratio_vs_R_at"]["100"] > 1.0


def test_discover_volumes_agree_with_frames_csv_curves_and_saved_maps(discovered):
    out, results = discovered
    curves = results["curves"]
    with open(out / "frames.csv", newline="") as fh:
        per_frame = {(int(r["frame"]), r["track"]): float(r["free_m3"]) for r in csv.DictReader(fh)}
    for name in ("R", "RC"):
        at = results["strategies"][name]["free_m3_at"]
        for p, frame in results["frames_at"].items():
            # The curve point at that frame, and the per-frame record (6 decimals).
            assert at[p] == curves[name]["free_m3"][curves["frames"].index(frame)]
            assert at[p] == pytest.approx(per_frame[(frame, name)], abs=5e-7), (name, p)
        # At 100 %: the free volume of the final map as saved.
        saved = OccupancyMap.load(out / "maps" / f"{name}.pdcmap")
        threshold = results["settings"]["free_prob"]
        assert at["100"] == pytest.approx(saved.free_volume(threshold), rel=1e-9)
