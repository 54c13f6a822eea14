"""Reports: Markdown + HTML with the table, the claims and the figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from pdcmap.evaluation.protocol import EvaluationConfig, discover, evaluate
from pdcmap.evaluation.report import check_claims, write_report

from _eval_scene import OracleCompletion, map_config, room_sequence


def test_evaluate_report_files(tmp_path):
    seq, cfg = room_sequence(6), map_config()
    evaluate(seq, cfg, tmp_path, completion=OracleCompletion(),
             config=EvaluationConfig(strategies=["R", "RC-maxdepth", "RC"], curve_every=2, mesh_samples=1000),
             progress=False)
    written = write_report(tmp_path)  # reads results.json
    md = written["markdown"].read_text()
    html = written["html"].read_text()
    for text in (md, html):
        assert "R+C (ours)" in text and "R+C, max depth" in text
        assert "figures/free_space_curves.png" in text and "figures/cross_sections.png" in text
    results = json.loads((tmp_path / "results.json").read_text())
    rc = results["strategies"]["RC"]["correct_free_m3"]
    assert f"{rc:.2f}" in md
    assert "PASS: RC correct free space >= 1.3 x R" in md
    assert "network sigma > 2 x quadratic sigma, carving up to 1 sigma" in md  # the fusion settings
    assert "stopping in front of surfaces already in the map" in md
    assert html.startswith("<!DOCTYPE html>") and "<table>" in html
    curves = np.asarray(Image.open(written["curves"]))
    sections = np.asarray(Image.open(written["sections"]))
    assert curves.shape[0] > 200 and curves.shape[1] > 400
    # The cross-section figure shows the map colours: free blue and occupied red.
    rgb = sections[..., :3].reshape(-1, 3).astype(int)
    assert ((rgb == (38, 84, 204)).all(1)).sum() > 1000
    assert ((rgb == (214, 39, 40)).all(1)).sum() > 50


def test_discover_report(tmp_path):
    seq, cfg = room_sequence(4), map_config()
    results = discover(seq, cfg, tmp_path, completion=OracleCompletion(),
                       config=EvaluationConfig(strategies=["R", "RC"], curve_every=1), progress=False)
    written = write_report(tmp_path, results)
    md = written["markdown"].read_text()
    assert "| 25 % (m³) | 50 % (m³) | 75 % (m³) | 100 % (m³) |" in md
    assert "x R)" in md  # ratios of RC against R
    assert written["curves"].is_file() and written["sections"].is_file()


def test_check_claims_flags_failures():
    results = {"strategies": {
        "R": {"correct_free_m3": 10.0, "incorrect_free_m3": 0.0, "mesh_accuracy_m": 0.1},
        "RC-quadratic": {"correct_free_m3": 13.0, "incorrect_free_m3": 0.5, "mesh_accuracy_m": 0.5},
        "RC-maxdepth": {"correct_free_m3": 13.0, "incorrect_free_m3": 0.2, "mesh_accuracy_m": 0.5},
        "RC": {"correct_free_m3": 12.0, "incorrect_free_m3": 0.3, "mesh_accuracy_m": 0.35},
    }}
    claims = {c["claim"]: c["passed"] for c in check_claims(results)}
    assert claims == {
        "RC correct free space >= 1.3 x R": False,
        "RC incorrect free space <= 5 % of its correct free space": True,
        "RC incorrect free space < RC-quadratic": True,
        "RC incorrect free space < RC-maxdepth": False,
        "RC mesh accuracy within 3 x R": False,
    }
    assert check_claims({"strategies": {"R": {"correct_free_m3": 1.0}}}) == []


def test_figure_written_whole_or_not_at_all(tmp_path, monkeypatch):
    """A plot that fails while saving leaves the previous figure as it was."""
    import matplotlib.figure
    import pytest

    from pdcmap.evaluation.report import plot_free_space_curves

    results = {"strategies": {"R": {}, "RC": {}}, "curves": {
        "frames": [1, 2, 3],
        "R": {"free_m3": [1.0, 2.0, 3.0]},
        "RC": {"free_m3": [1.5, 3.0, 4.5]},
    }}
    path = plot_free_space_curves(results, tmp_path / "figures" / "curves.png")
    before = path.read_bytes()
    assert Image.open(path).size[0] > 100

    def broken_savefig(self, fname, **kwargs):
        half = b"\x89PNG half an image"
        if hasattr(fname, "write"):
            fname.write(half)
        else:
            Path(fname).write_bytes(half)
        raise OSError("disk full")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken_savefig)
    with pytest.raises(OSError, match="disk full"):
        plot_free_space_curves(results, path)
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == ["curves.png"]  # no temporary left


def test_the_report_states_the_free_space_only_rule_or_that_it_is_off():
    from pdcmap.evaluation.report import free_only_rule

    on = free_only_rule({"free_only_factor": 2.0, "free_only_margin_sigmas": 1.0, "stop_at_known_surfaces": True})
    assert on == ("free-space-only rule: network sigma > 2 x quadratic sigma, carving up to 1 sigma in front of "
                  "the completed depth and stopping in front of surfaces already in the map")
    bounded = free_only_rule({"free_only_factor": 2.0, "free_only_margin_sigmas": 1.0, "rule": "bounded",
                              "free_only_cap": 6, "stop_at_known_surfaces": False})
    assert bounded == ("free-space-only rule: network sigma > 2 x quadratic sigma, carving up to 1 sigma in front "
                       "of the completed depth, at most 6 such updates per voxel (the sensor overriding)")
    paper = free_only_rule({"free_only_factor": 2.0, "free_only_margin_sigmas": 1.0, "rule": "paper"})
    assert "carving up to the completed depth (the paper's rule)" in paper
    # 0 is off; results.json of earlier versions hold "inf" (a string) for off.
    for off in (0, 0.0, -1.0, "inf", float("inf")):
        assert free_only_rule({"free_only_factor": off}) == "free-space-only rule: off"
    assert free_only_rule({}) is None


def test_a_report_of_results_with_the_rule_off_is_written(tmp_path):
    from pdcmap.evaluation.fusion import FusionConfig

    seq, cfg = room_sequence(4), map_config()
    discover(seq, cfg, tmp_path, completion=OracleCompletion(),
             config=EvaluationConfig(strategies=["R", "RC"], curve_every=2, fusion=FusionConfig(free_only_factor=0)),
             progress=False)
    results = json.loads((tmp_path / "results.json").read_text())
    results["settings"]["evaluation"]["fusion"]["free_only_factor"] = "inf"  # as earlier versions wrote it
    (tmp_path / "results.json").write_text(json.dumps(results))
    assert "free-space-only rule: off" in write_report(tmp_path)["markdown"].read_text()
