"""Result dataclasses serialise to results.json."""

from __future__ import annotations

import json

from pdcmap.evaluation.results import (
    DiscoverCurves,
    DiscoveredFreeSpace,
    DiscoverResult,
    EvaluationCurves,
    EvaluationResult,
    ReferenceScores,
    StrategyScores,
)


def _scores(**kw):
    values = dict(correct_free_m3=2.0, incorrect_free_m3=0.1, mesh_accuracy_m=0.02,
                  mesh_accuracy_eval_to_ref_m=None, scene_mesh_accuracy_m=None, free_m3=2.5,
                  occupied_m3=1.0, mesh_faces=10, incorrect_share=0.05)
    values.update(kw)
    return StrategyScores(**values)


def test_evaluation_result_json_keeps_the_results_json_layout():
    result = EvaluationResult(
        strategies={"R": _scores(correct_vs_R=1.0), "RC": _scores(correct_free_m3=3.0, correct_vs_R=1.5)},
        frames=4, reference=ReferenceScores(5.0, 1.0, None, 12),
        curves=EvaluationCurves([1, 3], [4.0, 5.0], {"R": [1.0, 2.0], "RC": [1.5, 3.0]},
                                {"R": [0.0, 0.1], "RC": [0.0, 0.1]}),
        sections=None, sequence="room", settings={"map": {"voxel_size": 0.1}}, elapsed_s=1.5)
    data = result.to_json()
    assert list(data) == ["strategies", "frames", "reference", "curves", "sections", "sequence", "settings",
                          "elapsed_s"]
    assert list(data["strategies"]["RC"])[-2:] == ["incorrect_share", "correct_vs_R"]
    assert data["curves"] == {"frames": [1, 3], "reference_free_m3": [4.0, 5.0],
                              "R": {"correct_free_m3": [1.0, 2.0], "incorrect_free_m3": [0.0, 0.1]},
                              "RC": {"correct_free_m3": [1.5, 3.0], "incorrect_free_m3": [0.0, 0.1]}}
    assert result["strategies"]["RC"]["correct_vs_R"] == 1.5
    assert "correct_vs_R" not in _scores().to_json()  # no R to compare with
    assert json.loads(json.dumps(data)) == data


def test_discover_result_json():
    result = DiscoverResult(
        strategies={"RC": DiscoveredFreeSpace({"50": 1.0, "100": 2.0}, 0.5)}, frames=2,
        frames_at={"50": 0, "100": 1}, curves=DiscoverCurves([0, 1], {"RC": [1.0, 2.0]}), sections=None,
        sequence="teddy", settings={}, elapsed_s=0.1)
    data = result.to_json()
    assert data["strategies"] == {"RC": {"free_m3_at": {"50": 1.0, "100": 2.0}, "occupied_m3": 0.5}}
    assert data["curves"] == {"frames": [0, 1], "RC": {"free_m3": [1.0, 2.0]}}
    assert result["frames_at"] == {"50": 0, "100": 1}
