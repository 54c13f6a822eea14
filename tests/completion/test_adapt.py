"""Adapting a model to a sequence by hiding its own depth (pdcmap.completion.adapt, pdcmap adapt)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml
from completion_toy import tiny_train_config, toy_datasets, toy_sequence, write_toy_layout

from pdcmap.completion.adapt import AdaptConfig, TeacherDataset, adapt_to_sequence, hide_plan, range_cuts, teacher_labels
from pdcmap.completion.checkpoint import load_checkpoint
from pdcmap.completion.evaluate import CompletionEvalConfig, evaluate_completion
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.completion.train import Trainer
from pdcmap.data.frame import InMemorySequence
from pdcmap.data.hide import HiddenSequence, HideMode, measured
from pdcmap.errors import ConfigError, DataError


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """A tiny model trained on the toy generator (the model adaptation starts from)."""
    out = tmp_path_factory.mktemp("tiny")
    train, val = toy_datasets()
    return Trainer(tiny_train_config(out / "run"), train_data=train, val_data=val).run()


def _config(out, model, **changes):
    values = dict(out_dir=str(out), checkpoint=str(model), epochs=2, lr=2e-3, warmup_steps=2, size=[32, 48],
                  batch_size=2, val_frames=2, threads=1, progress=False)
    values.update(changes)
    return AdaptConfig(**values)


def test_range_cuts_are_quantiles_of_the_measured_depth():
    seq = toy_sequence(5, seed=3)
    depth = np.concatenate([f.depth[measured(f.depth)] for f in seq])
    cuts = range_cuts(seq, [0.3, 0.8])
    assert cuts == pytest.approx([np.quantile(depth, 0.3), np.quantile(depth, 0.8)], abs=0.006)
    frames = list(seq)
    for f in frames:
        f.depth[:] = 0.0
    with pytest.raises(DataError, match="no measured depth"):
        range_cuts(InMemorySequence(frames, name="empty"), [0.5])


def test_hide_plan_has_equal_shares_of_range_cuts_and_other_holes():
    seq = toy_sequence(4, seed=3)
    plan = hide_plan(seq, AdaptConfig(range_quantiles=[0.2, 0.5, 0.8], other_modes=["transplant", "blobs"]))
    kinds = [m.kind for m, _ in plan]
    assert kinds == ["range"] * 3 + ["transplant", "blobs", "transplant"]
    # a mode repeated draws other masks: its seed differs
    seeds = [s for _, s in plan]
    assert len(set(seeds)) == len(seeds)
    with pytest.raises(ConfigError, match="other_modes"):
        AdaptConfig(other_modes=["range"])
    with pytest.raises(ConfigError, match="range_quantiles"):
        AdaptConfig(range_quantiles=[1.5])


def test_teacher_targets_lie_on_the_sensors_own_holes_only(tiny_model):
    seq = toy_sequence(3, seed=4)
    cfg = AdaptConfig(progress=False)
    labels = teacher_labels(seq, tiny_model, cfg)
    for frame, (depth, sigma) in zip(seq, labels):
        own = ~measured(frame.depth)
        assert own.any() and (depth[own] > 0).all() and (sigma[own] > 0).all()
        assert (depth[~own] == 0).all() and (sigma[~own] == 0).all()
    hidden = [HiddenSequence(seq, HideMode("range", range_cuts(seq, [0.5])[0]), 0)]
    data = TeacherDataset(hidden, labels, 64, None)
    sample = data[1]
    assert sample["teacher_depth"].shape == sample["depth"].shape
    # a hidden pixel has its raw depth as target and no teacher target; an own hole the reverse
    own = sample["teacher_depth"] > 0
    assert (sample["depth_gt"][own] == 0).all() and (sample["depth_gt"][~own & (sample["depth"] == 0)] > 0).any()


def test_adapting_learns_the_sequence_and_records_what_it_saw(tmp_path, tiny_model):
    seq = toy_sequence(12, seed=5).between(2, 12)
    model = adapt_to_sequence(seq, _config(tmp_path / "adapt", tiny_model, epochs=4))
    before, after = load_checkpoint(tiny_model, kind="model"), load_checkpoint(model, kind="model")
    meta = after["metadata"]["adapted"]
    assert meta["frames"] == [2, 12] and meta["from"] == str(tiny_model)
    assert after["metadata"].get("calibration") is None  # not calibrated unless asked
    assert [name for name, _ in meta["hide"]][3:] == ["transplant", "blobs", "edges"]
    # only the completion network (and its boundary-consistency net) learnt
    for name in ("normals", "boundaries"):
        for k, v in before["networks"][name].items():
            assert torch.equal(v, after["networks"][name][k]), (name, k)
    changed = [not torch.equal(v, after["networks"]["completion"][k])
               for k, v in before["networks"]["completion"].items()]
    assert any(changed)
    # and it brings back this sequence's hidden depth better than before, on frames it was not adapted on
    later = HiddenSequence(toy_sequence(14, seed=5).between(12, 14), HideMode("range", range_cuts(seq, [0.55])[0]), 9)
    cfg = CompletionEvalConfig(batch_size=2)
    scores = evaluate_completion([later], {"before": CompletionPipeline.from_checkpoint(tiny_model, device="cpu"),
                                           "after": CompletionPipeline.from_checkpoint(model, device="cpu")},
                                 cfg, progress=False)
    rmse = {name: r.metrics("holes")["rmse"] for name, r in scores.methods.items()}
    assert rmse["after"] < rmse["before"]


def test_an_adapt_folder_is_not_overwritten(tmp_path, tiny_model):
    seq = toy_sequence(4, seed=6)
    cfg = _config(tmp_path / "adapt", tiny_model, epochs=1, val_frames=0, calibrate=True, calibration_frames=2)
    model = adapt_to_sequence(seq, cfg)
    # asked for, the calibration is fitted on the hidden depth and travels in the model
    calibration = load_checkpoint(model, kind="model")["metadata"]["calibration"]
    assert "hidden again: range" in calibration["info"]["fitted_on"]
    assert CompletionPipeline.from_checkpoint(model, device="cpu").calibration is not None
    with pytest.raises(ConfigError, match="already holds a training run"):
        adapt_to_sequence(seq, cfg)
    adapt_to_sequence(seq, cfg, resume=True)  # a finished run resumes to the same model
    with pytest.raises(DataError, match="at least two"):
        adapt_to_sequence(toy_sequence(1, seed=6), _config(tmp_path / "one", tiny_model))


def test_command_line_adapt(tmp_path, tiny_model, capsys):
    from pdcmap.cli import main

    layout = write_toy_layout(tmp_path / "seq", n=6, seed=7)
    cfg = tmp_path / "adapt.yaml"
    cfg.write_text(yaml.safe_dump({"size": [32, 48], "batch_size": 2, "val_frames": 2, "threads": 1,
                                   "epochs": 1, "warmup_steps": 1, "teacher_weight": 0.0}))
    out = tmp_path / "run"
    code = main(["adapt", str(layout), "--frames", "1:5", "--out", str(out), "--checkpoint", str(tiny_model),
                 "--config", str(cfg), "--no-progress"])
    assert code == 0
    text = capsys.readouterr().out
    assert "4 frames x 6 hide modes" in text and "adapted model" in text
    assert load_checkpoint(out / "model.pt", kind="model")["metadata"]["adapted"]["frames"] == [1, 5]
    code = main(["adapt", str(layout), "--frames", "9:12", "--out", str(tmp_path / "none"),
                 "--checkpoint", str(tiny_model), "--config", str(cfg), "--no-progress"])
    assert code != 0
    assert "hold no frame" in capsys.readouterr().err
