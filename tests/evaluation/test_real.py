"""Real-data evaluation (hide real depth, complete, score) on the known box room."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pdcmap.completion import completed_io as cio
from pdcmap.completion.baselines import get_baseline
from pdcmap.completion.metrics import CompletionMetrics
from pdcmap.completion.sources import CompletedFolder, MethodCompletion
from pdcmap.data.frame import InMemorySequence
from pdcmap.data.hide import HiddenSequence, HideMode
from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.protocol import EvaluationConfig
from pdcmap.evaluation.real import RealEvaluationConfig, evaluate_real
from pdcmap.evaluation.report import write_real_report

from _eval_scene import map_config, room_sequence

# Raw depth over the whole room (up to ~3 m), with a 6x6 hole per frame.
N_FRAMES = 8


def raw_room():
    return room_sequence(N_FRAMES, max_range=10.0)


class Lookup:
    """Completes a frame with its true depth times ``scale`` (found by its colour image),
    sigma ``sigma``; records every depth image it is given."""

    def __init__(self, sequence, scale=1.0, sigma=0.05):
        self.truth = {f.rgb.tobytes(): f.depth_gt for f in sequence}
        self.scale, self.sigma = scale, sigma
        self.inputs: list[np.ndarray] = []

    def complete(self, rgb, depth):
        self.inputs.append(np.array(depth, copy=True))
        gt = self.truth[np.asarray(rgb).tobytes()]
        return (gt * self.scale).astype(np.float32), np.full(gt.shape, self.sigma, np.float32)


def config(*modes, strategies=("R", "RC"), **kw):
    return RealEvaluationConfig(modes=list(modes), evaluation=EvaluationConfig(
        strategies=list(strategies), curve_every=4, mesh_samples=2000, save_every=3), **kw)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    out = tmp_path_factory.mktemp("real")
    seq = raw_room()
    network = Lookup(seq, scale=1.0)
    methods = {"network": MethodCompletion(network, "lookup"),
               "nearest": MethodCompletion(get_baseline("nearest"), "baseline:nearest")}
    cfg = config(HideMode("range", 2.0), HideMode("transplant"), stride=2)
    result = evaluate_real(seq, map_config(), out, methods, map_completion=methods["network"], config=cfg,
                           progress=False)
    return out, result, seq, network, cfg


def test_hidden_pixels_never_reach_a_completion(evaluated):
    """Every depth image the scored methods and the maps' completion were given is a
    hidden frame: zero on its hidden pixels, the raw depth elsewhere."""
    _, _, seq, network, cfg = evaluated
    # Per mode: the scored frames 0, 2, 4, 6, then every frame for the map (RC).
    expected = [HiddenSequence(seq, m, cfg.seed, cfg.hide)[i] for m in cfg.modes
                for i in [0, 2, 4, 6, *range(N_FRAMES)]]
    assert len(network.inputs) == len(expected)
    hidden_total = 0
    for depth, f in zip(network.inputs, expected):
        mask = f.extras["hidden"]
        np.testing.assert_array_equal(depth, f.depth)
        assert np.all(depth[mask] == 0)
        raw = seq[f.index].depth
        np.testing.assert_array_equal(depth[~mask], raw[~mask])
        hidden_total += int((mask & (raw > 0)).sum())
    assert hidden_total > 0.1 * sum(d.size for d in network.inputs)


def test_results_json_has_the_documented_keys(evaluated):
    out, result, _, _, _ = evaluated
    data = json.loads((out / "results.json").read_text())
    assert data == json.loads(json.dumps(result.to_json()))
    assert data["mode"] == "range2m" and data["map_mode"] == "range2m"
    assert isinstance(data["completion"]["network"]["hole_rmse_m"], float)
    assert isinstance(data["completion"]["network"]["within_1sigma"], float)
    assert isinstance(data["completion"]["nearest"]["hole_rmse_m"], float)
    for name in ("R", "RC"):
        for key in ("correct_free_m3", "incorrect_free_m3", "free_outside_reference_m3", "mesh_accuracy_m"):
            assert isinstance(data["strategies"][name][key], float), (name, key)
    assert data["reference"]["free_m3"] > 0
    assert set(data["modes"]) == {"range2m", "transplant"}
    assert data["modes"]["transplant"]["mode"]["range_holes"] is False
    for mode in data["modes"].values():
        assert (out / mode["map_dir"] / "maps" / "reference.pdcmap").is_file()


def test_completion_scores_are_those_of_the_hidden_pixels(evaluated):
    _, result, seq, _, cfg = evaluated
    mode = cfg.modes[0]
    hidden = HiddenSequence(seq, mode, cfg.seed, cfg.hide)
    direct = CompletionMetrics(seed=cfg.seed)
    n_hidden = 0
    for i in (0, 2, 4, 6):
        f = hidden[i]
        mask = f.extras["hidden"]
        n_hidden += int(mask.sum())
        d, s = get_baseline("nearest").complete(f.rgb, f.depth)
        direct.update(d, seq[i].depth, s, region=mask)
    scores = result.modes["range2m"].completion
    assert result.modes["range2m"].hidden["hidden_pixels"] == n_hidden == scores["nearest"].n_pixels
    assert scores["nearest"].hole_rmse_m == pytest.approx(direct.result()["rmse"], rel=1e-9)
    assert scores["nearest"].within_1sigma == pytest.approx(direct.result()["calib_1sigma"], rel=1e-9)
    # The exact completion is off by the raw depth's own noise (3 mm) on the hidden
    # pixels; nearest fills the far walls too near.
    assert scores["network"].hole_rmse_m == pytest.approx(0.003, abs=0.0005)
    assert scores["network"].within_1sigma == 1.0
    assert scores["nearest"].hole_rmse_m > 0.2 and scores["nearest"].median_error_m < 0
    # Every hidden pixel lies beyond the cut: the depth bins below 2 m are empty.
    bins = {tuple(b["depth_m"]): b["n_pixels"] for b in scores["nearest"].by_depth}
    assert bins[(0.0, 1.0)] == bins[(1.0, 2.0)] == 0 and bins[(2.0, 3.0)] > 0
    assert sum(bins.values()) == n_hidden
    assert sum(scores["nearest"].histogram["share"]) == pytest.approx(1.0)


def test_map_scores_add_up_and_an_exact_completion_adds_correct_free_space(evaluated):
    _, result, _, _, _ = evaluated
    for mode in result.modes.values():
        for s in mode.strategies.values():
            parts = s.correct_free_m3 + s.incorrect_free_m3 + s.free_outside_reference_m3
            assert parts == pytest.approx(s.free_m3, rel=1e-9)
            assert s.incorrect_occupied_m3 <= s.incorrect_free_m3 + 1e-12
            assert s.correct_free_m3 <= mode.reference.free_m3 + 1e-9
    r, rc = result.modes["range2m"].strategies["R"], result.modes["range2m"].strategies["RC"]
    # Beyond the 2 m cut only completion finds the far half of the room, and finds it right.
    assert rc.correct_free_m3 > 1.5 * r.correct_free_m3
    assert rc.incorrect_free_m3 < 0.02 * rc.correct_free_m3
    assert r.correct_vs_R == 1.0 and rc.correct_vs_R == pytest.approx(rc.correct_free_m3 / r.correct_free_m3)


def test_an_overshooting_completion_shows_as_incorrect_and_outside_free_space(tmp_path):
    seq = raw_room()
    runs = {}
    for scale in (1.0, 1.4):
        source = MethodCompletion(Lookup(seq, scale=scale, sigma=0.02), f"lookup x{scale}")
        runs[scale] = evaluate_real(seq, map_config(), tmp_path / str(scale), {}, map_completion=source,
                                    config=config(HideMode("range", 2.0)), progress=False)
    exact, over = (runs[s].modes["range2m"].strategies["RC"] for s in (1.0, 1.4))
    # Completed 40 % too far, with a confident sigma, RC carves through the walls: free
    # space where the reference saw the walls, and behind them, where it saw nothing.
    assert over.incorrect_occupied_m3 > 10 * max(exact.incorrect_occupied_m3, 1e-3)
    assert over.free_outside_reference_m3 > 10 * max(exact.free_outside_reference_m3, 1e-3)


def test_finished_parts_are_reused_on_resume_and_redone_with_other_settings(tmp_path):
    seq = raw_room()
    counting = Lookup(seq)
    methods = {"network": MethodCompletion(counting, "lookup")}
    cfg = config(HideMode("range", 2.0), strategies=("R",))
    first = evaluate_real(seq, map_config(), tmp_path, methods, config=cfg, progress=False)
    calls = len(counting.inputs)
    again = evaluate_real(seq, map_config(), tmp_path, methods, config=cfg, resume=True, progress=False)
    assert len(counting.inputs) == calls  # nothing completed again
    a, b = first.to_json(), again.to_json()
    a.pop("elapsed_s"), b.pop("elapsed_s")
    assert a == b
    other = config(HideMode("range", 2.0), strategies=("R",), seed=1)
    evaluate_real(seq, map_config(), tmp_path, methods, config=other, resume=True, progress=False)
    assert len(counting.inputs) == 2 * calls


def test_report_has_tables_and_figures(evaluated):
    out, result, _, _, _ = evaluated
    written = write_real_report(out, result)
    md = written["markdown"].read_text()
    assert "range holes" in md and "other holes" in md and "Free outside reference" in md
    assert "| range2m | network |" in md and "| transplant | nearest-valid fill |" in md
    for key in ("error_histograms", "reliability", "rmse_by_depth", "sections_range2m", "sections_transplant"):
        assert written[key].read_bytes()[:4] == b"\x89PNG", key
    assert "<table>" in written["html"].read_text()
    # The report can be made again from the folder alone.
    assert write_real_report(out)["markdown"].read_text() == md


def test_bad_input_gives_clear_errors(tmp_path):
    seq = raw_room()
    methods = {"nearest": MethodCompletion(get_baseline("nearest"), "baseline:nearest")}
    deepest = max(float(f.depth.max()) for f in seq)
    with pytest.raises(DataError, match=f"beyond 9 m \\(the deepest is {deepest:.2f} m\\)"):
        evaluate_real(seq, None, tmp_path / "a", methods, config=config(HideMode("range", 9.0), map_modes=[]),
                      progress=False)
    empty = InMemorySequence([f.with_depth(np.zeros_like(f.depth)) for f in seq])
    with pytest.raises(DataError, match="too little real depth"):
        evaluate_real(empty, None, tmp_path / "b", methods, config=config(HideMode("transplant"), map_modes=[]),
                      progress=False)
    no_poses = InMemorySequence([f.__class__(**{**f.__dict__, "T_WC": None}) for f in seq])
    with pytest.raises(DataError, match="camera pose"):
        evaluate_real(no_poses, map_config(), tmp_path / "c", methods, config=config(HideMode("range", 2.0)),
                      progress=False)
    cio.complete_sequence(seq, get_baseline("nearest"), tmp_path / "comp", info={"method": "nearest"},
                          copy_source=False, progress=False)
    folder = CompletedFolder(tmp_path / "comp")  # completions of the full frames
    with pytest.raises(ConfigError, match="saw the hidden depth"):
        evaluate_real(seq, map_config(), tmp_path / "d", methods, map_completion=folder,
                      config=config(HideMode("range", 2.0)), progress=False)
    with pytest.raises(ConfigError, match="not among the hide modes"):
        config(HideMode("range", 2.0), map_modes=["transplant"])
