"""Evaluation of completion methods: regions, tables, plots and results.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pdcmap.completion import metrics as M
from pdcmap.completion.baselines import get_baseline
from pdcmap.completion.evaluate import CompletionEvalConfig as EvaluationConfig, evaluate_completion
from pdcmap.data.frame import InMemorySequence
from pdcmap.errors import ConfigError, DataError


class GroundTruthPlusNoise:
    """An oracle-like method: the true depth plus noise of a known, per-pixel sigma."""

    def __init__(self, frames, seed=0):
        self.frames = frames
        self.rng = np.random.default_rng(seed)

    def complete(self, rgb, depth):
        gt = next(f.depth_gt for f in self.frames if np.array_equal(f.depth, depth))
        sigma = np.where(depth > 0, 0.01, 0.2).astype(np.float32)
        return (gt + self.rng.normal(0, sigma)).astype(np.float32), sigma


def test_evaluate_regions_and_outputs(tmp_path, holey_sequence):
    frames = list(holey_sequence)
    methods = {"noisy-gt": GroundTruthPlusNoise(frames), "ipbasic": get_baseline("ipbasic")}
    ev = evaluate_completion([holey_sequence], methods, progress=False)
    assert ev.n_frames == len(frames)
    # Region pixel counts follow the raw-depth validity.
    n_holes = sum(int((f.depth == 0).sum()) for f in frames)
    n_all = sum(f.depth_gt.size for f in frames)
    m_all, m_holes = ev.metrics("noisy-gt", "all"), ev.metrics("noisy-gt", "holes")
    assert m_all["n_pixels"] == n_all and m_holes["n_pixels"] == n_holes
    assert ev.metrics("noisy-gt", "valid")["n_pixels"] == n_all - n_holes
    # The noisy ground truth has the noise it was given, is calibrated, and ranks well.
    assert m_holes["rmse"] == pytest.approx(0.2, rel=0.1)
    assert m_holes["calib_1sigma"] == pytest.approx(0.683, abs=0.05)
    assert ev.sigma_ratio("noisy-gt") == pytest.approx(20.0)
    assert m_all["ause_rmse"] < 0.5 * m_all["ause_rmse_random"]
    # Hole pixels of IP-Basic match a direct computation.
    direct = M.CompletionMetrics()
    for f in frames:
        d, s = get_baseline("ipbasic").complete(f.rgb, f.depth)
        direct.update(d, f.depth_gt, s, region=f.depth == 0)
    assert ev.metrics("ipbasic", "holes")["rmse"] == pytest.approx(direct.result()["rmse"], rel=1e-9)
    assert ev.metrics("ipbasic", "holes")["ause_mae"] == pytest.approx(direct.result()["ause_mae"], rel=1e-9)
    # The overshoot volume uses each frame's focal lengths.
    volume = sum(M.overshoot_volume(np.where(f.depth == 0, get_baseline("ipbasic").complete(f.rgb, f.depth)[0], 0),
                                    np.where(f.depth == 0, f.depth_gt, 0), f.intrinsics.fx, f.intrinsics.fy)
                 for f in frames)
    assert volume > 0
    assert ev.metrics("ipbasic", "holes")["overshoot_m3_per_frame"] == pytest.approx(volume / len(frames), rel=1e-9)

    written = ev.write(tmp_path / "out")
    assert {"results.json", "results.md", "sparsification_ipbasic_holes.png",
            "sparsification_noisy-gt_all.png"} <= set(written)
    assert (tmp_path / "out" / "sparsification_ipbasic_all.png").read_bytes()[:4] == b"\x89PNG"
    data = json.loads((tmp_path / "out" / "results.json").read_text())
    assert data["methods"]["ipbasic"]["holes"]["rmse"] == pytest.approx(ev.metrics("ipbasic", "holes")["rmse"])
    curves = data["methods"]["ipbasic"]["all"]["curves"]
    assert len(curves["fractions"]) == 100 and curves["rmse_oracle"][0] == pytest.approx(1.0)
    md = (tmp_path / "out" / "results.md").read_text()
    assert "## Hole pixels" in md and "| ipbasic |" in md and "AUSE RMSE" in md and "δ1.25³" in md
    assert "## Overshoot" in md and "| noisy-gt | holes |" in md


def test_evaluate_frame_selection_and_batches(holey_sequence):
    method = get_baseline("telea")
    one = evaluate_completion([holey_sequence], {"t": method}, EvaluationConfig(stride=2), progress=False)
    assert one.n_frames == 2
    batched = evaluate_completion([holey_sequence, holey_sequence], {"t": method},
                                  EvaluationConfig(max_frames=3, batch_size=2), progress=False)
    assert batched.n_frames == 6
    assert batched.metrics("t", "all")["n_pixels"] == 6 * 48 * 64


def test_evaluate_needs_ground_truth(holey_sequence):
    frames = [f.__class__(**{**f.__dict__, "depth_gt": None}) for f in holey_sequence]
    with pytest.raises(DataError, match="no ground-truth depth"):
        evaluate_completion([InMemorySequence(frames)], {"t": get_baseline("telea")}, progress=False)
    with pytest.raises(ValueError):
        EvaluationConfig(stride=0)


@pytest.mark.parametrize("bad", [dict(stride=0), dict(max_frames=0), dict(batch_size=0)])
def test_completion_eval_config_refuses_values_below_one(bad):
    """A ConfigError, which is also a ValueError (what callers have caught so far)."""
    with pytest.raises(ConfigError, match="at least 1") as info:
        EvaluationConfig(**bad)
    assert isinstance(info.value, ValueError)


def test_hole_pixels_scored_per_depth_bin(holey_sequence):
    """Each bin holds the hole pixels of its true depths; together they are the holes."""
    frames = list(holey_sequence)
    method = get_baseline("nearest")
    edges = (0.0, 1.5, 2.3, float("inf"))
    ev = evaluate_completion([holey_sequence], {"n": method}, EvaluationConfig(depth_bins=edges), progress=False)
    bins = ev.methods["n"].bin_metrics()
    assert [b["depth_m"] for b in bins] == [[0.0, 1.5], [1.5, 2.3], [2.3, float("inf")]]
    for (lo, hi), b in zip(zip(edges[:-1], edges[1:]), bins):
        direct = M.CompletionMetrics()
        for f in frames:
            d, s = method.complete(f.rgb, f.depth)
            direct.update(d, f.depth_gt, s, region=(f.depth == 0) & (f.depth_gt >= lo) & (f.depth_gt < hi))
        assert b["n_pixels"] == direct.n_pixels > 0
        assert b["rmse"] == pytest.approx(direct.result()["rmse"], rel=1e-9)
    assert sum(b["n_pixels"] for b in bins) == ev.metrics("n", "holes")["n_pixels"]
    assert ev.to_dict()["methods"]["n"]["holes_by_depth"][1]["n_pixels"] == bins[1]["n_pixels"]
    with pytest.raises(ConfigError, match="ascending"):
        EvaluationConfig(depth_bins=(2.0, 1.0))


def test_range_and_other_holes_split_the_holes_by_cause(holey_sequence):
    from dataclasses import replace

    from pdcmap.data.frame import HOLE_MATERIAL, HOLE_RANGE

    frames = []
    for f in holey_sequence:
        cause = np.where(f.depth == 0, HOLE_MATERIAL, 0).astype(np.uint8)
        cause[:, : f.depth.shape[1] // 2][f.depth[:, : f.depth.shape[1] // 2] == 0] = HOLE_RANGE
        frames.append(replace(f, hole_cause=cause))
    seq = InMemorySequence(frames)
    ev = evaluate_completion([seq], {"ipbasic": get_baseline("ipbasic")}, progress=False)
    n_range = sum(int(((f.depth == 0) & (f.hole_cause == HOLE_RANGE)).sum()) for f in frames)
    holes, rng, other = (ev.metrics("ipbasic", r) for r in ("holes", "range_holes", "other_holes"))
    assert rng["n_pixels"] == n_range > 0
    assert rng["n_pixels"] + other["n_pixels"] == holes["n_pixels"]
    # The pooled squared errors of the two parts add up to those of all holes.
    assert (rng["rmse"] ** 2 * rng["n_pixels"] + other["rmse"] ** 2 * other["n_pixels"]) == pytest.approx(
        holes["rmse"] ** 2 * holes["n_pixels"], rel=1e-9)
    assert "Range holes" in ev.markdown() and "Other holes" in ev.markdown()
    # Without hole causes (real frames) the two regions are empty and left out of the table.
    plain = evaluate_completion([holey_sequence], {"ipbasic": get_baseline("ipbasic")}, progress=False)
    assert plain.metrics("ipbasic", "range_holes")["n_pixels"] == 0
    assert "Range holes" not in plain.markdown()


def test_evaluate_hidden_scores_each_mode_on_its_hidden_pixels(holey_sequence):
    from pdcmap.completion.evaluate import evaluate_hidden
    from pdcmap.data.hide import HiddenSequence, parse_hide_mode

    cut = float(np.median([np.median(f.depth[f.depth > 0]) for f in holey_sequence]))
    modes = [f"range:{cut:.2f}", "transplant"]
    out = evaluate_hidden(holey_sequence, modes, {"nearest": get_baseline("nearest")}, seed=3)
    assert list(out) == modes
    for mode in modes:
        hidden = HiddenSequence(holey_sequence, parse_hide_mode(mode), 3)
        # Scored: the pixels without depth once hidden that the full raw depth measures.
        expected = sum(int(((f.depth == 0) & (f.depth_gt > 0)).sum()) for f in hidden)
        assert expected > 0
        assert out[mode]["nearest"].metrics("holes")["n_pixels"] == expected
