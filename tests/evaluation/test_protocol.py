"""The evaluation protocol (DESIGN §3.7) and free-space discovery on a known room."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.fusion import STRATEGIES, FusionConfig
from pdcmap.evaluation.protocol import EvaluationConfig, discover, discover_frames, evaluate
from pdcmap.mapping import OccupancyMap

from _eval_scene import OracleCompletion, map_config, room_mesh, room_sequence


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    seq = room_sequence(10)
    cfg = map_config()
    config = EvaluationConfig(curve_every=3, mesh_samples=5000, save_every=4)
    results = evaluate(seq, cfg, out, completion=OracleCompletion(sigma=0.01), config=config,
                       scene_mesh=room_mesh(), progress=False)
    return out, results, seq, cfg


def test_results_have_the_documented_shape(evaluated):
    out, results, seq, _ = evaluated
    assert results["frames"] == len(seq)
    assert list(results["strategies"]) == list(STRATEGIES)
    for entry in results["strategies"].values():
        for key in ("correct_free_m3", "incorrect_free_m3", "mesh_accuracy_m", "scene_mesh_accuracy_m"):
            assert isinstance(entry[key], float), key
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["strategies"]["RC"]["correct_free_m3"] == pytest.approx(
        results["strategies"]["RC"]["correct_free_m3"])
    assert (out / "curves.csv").is_file()
    for name in ("reference", *STRATEGIES):
        assert (out / "maps" / f"{name}.ply").is_file()
    assert set(results["sections"]["images"]) == {"GT", *STRATEGIES}


def test_numbers_follow_the_strategies_semantics(evaluated):
    _, results, _, _ = evaluated
    s = results["strategies"]
    ref_free = results["reference"]["free_m3"]
    # Raw depth stops at 2.2 m in a 5 x 3 m room: completion discovers much more.
    assert s["RC"]["correct_free_m3"] > 1.3 * s["R"]["correct_free_m3"]
    assert s["R"]["correct_free_m3"] + s["R"]["incorrect_free_m3"] <= ref_free * 1.05
    # With an exact completion RC is nearly all correct ...
    assert s["RC"]["incorrect_free_m3"] <= 0.05 * s["RC"]["correct_free_m3"]
    # ... while filling holes with 8 m carves free space through the walls.
    assert s["RC-maxdepth"]["incorrect_free_m3"] > 5 * max(s["RC"]["incorrect_free_m3"], 1e-3)
    # Correct free space can never exceed the reference's free space.
    for e in s.values():
        assert e["correct_free_m3"] <= ref_free + 1e-9
    # Meshes: the reference lies on the walls (to within a voxel).
    assert results["reference"]["scene_mesh_accuracy_m"] < 0.1
    assert s["R"]["mesh_accuracy_m"] < 0.5


def test_curves_grow_with_the_frames(evaluated):
    _, results, seq, _ = evaluated
    curves = results["curves"]
    assert curves["frames"] == [2, 5, 8, 9]
    ref = np.array(curves["reference_free_m3"])
    assert np.all(np.diff(ref) >= -1e-9)
    rc = np.array(curves["RC"]["correct_free_m3"])
    assert rc[-1] == pytest.approx(results["strategies"]["RC"]["correct_free_m3"])
    assert rc[-1] > rc[0]


def dying_map_factory(cfg, at_call: int, error):
    """A map factory whose maps, together, raise ``error`` at their ``at_call``-th integrate
    (a run killed part-way)."""
    calls = {"n": 0}

    def factory():
        m = OccupancyMap(cfg)
        real = m.integrate

        def integrate(*a, **k):
            calls["n"] += 1
            if calls["n"] == at_call:
                raise error
            return real(*a, **k)

        m.integrate = integrate
        return m

    return factory


def test_evaluate_resumes_to_the_same_results(tmp_path):
    seq = room_sequence(7)
    cfg = map_config()
    config = EvaluationConfig(strategies=["R", "RC"], curve_every=2, mesh_samples=2000, save_every=3)
    full = evaluate(seq, cfg, tmp_path / "a", completion=OracleCompletion(), config=config, progress=False)

    class Boom(Exception):
        pass

    factory = dying_map_factory(cfg, 3 * 5 + 1, Boom)  # during frame 5 (three maps per frame)
    with pytest.raises(Boom):
        evaluate(seq, cfg, tmp_path / "b", completion=OracleCompletion(), config=config, progress=False,
                 map_factory=factory)
    resumed = evaluate(seq, cfg, tmp_path / "b", completion=OracleCompletion(), config=config, resume=True,
                       progress=False)
    assert resumed["curves"] == full["curves"]
    assert resumed["strategies"] == full["strategies"]


def test_evaluate_needs_ground_truth(tmp_path):
    from dataclasses import replace

    from pdcmap.data.frame import InMemorySequence

    seq = room_sequence(3)
    no_gt = InMemorySequence([replace(seq[i], depth_gt=None) for i in range(3)])
    cfg = map_config()
    with pytest.raises(DataError, match="ground-truth"):
        evaluate(no_gt, cfg, tmp_path, config=EvaluationConfig(strategies=["R"]), progress=False)
    with pytest.raises(ConfigError, match="section frame"):
        evaluate(seq, cfg, tmp_path, config=EvaluationConfig(strategies=["R"], section_frame=9),
                 progress=False)


def test_discover_reports_free_space_at_quarters(tmp_path):
    seq = room_sequence(8)
    cfg = map_config()
    config = EvaluationConfig(strategies=["R", "RC"], curve_every=100)
    results = discover(seq, cfg, tmp_path, completion=OracleCompletion(), config=config, progress=False)
    assert results["frames"] == 8
    assert results["frames_at"] == {"25": 1, "50": 3, "75": 5, "100": 7}
    for name in ("R", "RC"):
        at = results["strategies"][name]["free_m3_at"]
        assert list(at) == ["25", "50", "75", "100"]
        assert at["25"] <= at["50"] <= at["75"] <= at["100"]
    r, rc = results["strategies"]["R"]["free_m3_at"], results["strategies"]["RC"]["free_m3_at"]
    assert all(rc[p] > r[p] for p in ("50", "75", "100"))
    assert json.loads((tmp_path / "results.json").read_text())["strategies"]["RC"]["free_m3_at"] == rc
    assert (tmp_path / "frames.csv").is_file()


def test_discover_frames():
    assert discover_frames(4) == {"25": 0, "50": 1, "75": 2, "100": 3}
    assert discover_frames(1) == {"25": 0, "50": 0, "75": 0, "100": 0}
    assert discover_frames(95)["100"] == 94


def test_discover_frames_csv_uses_the_configured_threshold(tmp_path):
    # frames.csv and results.json must measure free space with the same threshold.
    seq = room_sequence(4)
    config = EvaluationConfig(strategies=["R"], curve_every=100, evaluated_free_prob=0.2)
    results = discover(seq, map_config(), tmp_path, config=config, progress=False)
    with open(tmp_path / "frames.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["track"] == "R"]
    last = float(rows[-1]["free_m3"])
    assert last == pytest.approx(results["strategies"]["R"]["free_m3_at"]["100"], rel=1e-12)
    strict = OccupancyMap.load(tmp_path / "maps" / "R.pdcmap").free_volume(0.0004)
    assert last > strict  # a looser threshold counts more voxels as free


def test_discover_resume_refuses_a_changed_sequence(tmp_path):
    config = EvaluationConfig(strategies=["R"], curve_every=2, save_every=2)

    seq = room_sequence(6)
    cfg = map_config()
    factory = dying_map_factory(cfg, 5, RuntimeError("killed"))  # during frame 4, after the checkpoint at 4
    with pytest.raises(RuntimeError, match="killed"):
        discover(seq, cfg, tmp_path, config=config, progress=False, map_factory=factory)
    with pytest.raises(DataError, match="changed"):
        discover(room_sequence(6, seed=3), cfg, tmp_path, config=config, resume=True, progress=False)
    assert discover(seq, cfg, tmp_path, config=config, resume=True, progress=False)["frames"] == 6


def test_discover_with_the_bounded_rule_builds_and_records_capped_maps(tmp_path):
    seq = room_sequence(4)
    config = EvaluationConfig(strategies=["R", "RC"], curve_every=100,
                              fusion=FusionConfig(rule="bounded", free_only_cap=3, free_only_margin_sigmas=0.0))
    discover(seq, map_config(), tmp_path, completion=OracleCompletion(), config=config, progress=False)
    settings = json.loads((tmp_path / "results.json").read_text())["settings"]
    assert settings["map"]["sensor"]["free_only_cap"] == 3
    assert settings["evaluation"]["fusion"]["rule"] == "bounded"
