"""The beyond-range classifier: its labels and views' ranges, the head, its training
(deterministic, resumable), its file, the pipeline and ``pdcmap train-range``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from completion_toy import (HEAD_LEARNS, assert_same_weights, head_training, interrupt_at_call,  # noqa: F401
                           one_thread, tiny_model_file, toy_layout, toy_sequence)
from pdcmap.cli import main as cli_main
from pdcmap.completion import beyond_range as br
from pdcmap.completion import train_beyond_range as tr
from pdcmap.completion.checkpoint import save_checkpoint
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.completion.sources import beyond_range_source
from pdcmap.data.frame import InMemorySequence
from pdcmap.data.hide import HiddenSequence, HideMode
from pdcmap.errors import CheckpointError

pytestmark = pytest.mark.usefixtures("one_thread")

#: The toy frames' walls lie at 2.5-6 m, their boxes at 1-2 m: a 3 m range splits them.
RANGE = 3.0


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return tiny_model_file(tmp_path_factory.mktemp("m") / "m.pt", 40)


@pytest.fixture(scope="module")
def layout(tmp_path_factory):
    return toy_layout(tmp_path_factory.mktemp("toy") / "toy")


LEARNS = HEAD_LEARNS


def _config(model_path, layout, out, **kw):
    return tr.BeyondRangeTrainConfig(**head_training(model_path, layout, out, **{"sensor_range_m": RANGE, **kw}))


def test_labels_and_the_range_of_each_view():
    truth = torch.tensor([[1.0, 5.9, 6.1, 0.0]])
    assert br.beyond_range_labels(truth, 6.0).tolist() == [[0.0, 0.0, 1.0, 0.0]]
    seq = toy_sequence(2, seed=1)
    # a sequence without meta.yaml: the configured range; with the generator's: its own
    assert tr.sensor_range(seq, 6.0) == 6.0
    seq.meta = {"config": {"degradation": {"max_range": 4.5}}}
    assert tr.view_range(seq, 6.0) == 4.5
    assert tr.view_range(HiddenSequence(seq, HideMode("transplant"), 0, target="truth"), 6.0) == 4.5
    assert tr.view_range(HiddenSequence(seq, HideMode("range", 2.0), 0, target="truth"), 6.0) == 2.0
    assert tr.view_range(HiddenSequence(seq, HideMode("range", 9.0), 0, target="truth"), 6.0) == 4.5
    seq.meta = {"config": {"degradation": {"max_range": "far"}}}
    assert tr.sensor_range(seq, 6.0) == 6.0


def test_a_fresh_classifier_says_one_half_and_leaves_depth_and_sigma_alone(model_path):
    pipe = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    frame = toy_sequence(1, seed=2)[0]
    depth, sigma = pipe.complete(frame.rgb, frame.depth)
    pipe._set_range_head(br.BeyondRangeHead(pipe.module.completion))
    p = pipe.beyond_range_probability(frame.rgb, frame.depth)
    assert p.shape == frame.depth.shape and p.dtype == np.float32 and np.allclose(p, 0.5)
    d2, s2 = pipe.complete(frame.rgb, frame.depth)
    assert np.array_equal(depth, d2) and np.array_equal(sigma, s2)
    with pytest.raises(ValueError, match="no beyond-range classifier"):
        CompletionPipeline.from_checkpoint(model_path).beyond_range_probability(frame.rgb, frame.depth)


def test_training_learns_the_label_and_resumes_exactly(model_path, layout, tmp_path, monkeypatch):
    """Training lowers the cross-entropy of its batches from the fresh classifier's
    (log 2); it is deterministic, and a run killed after a saved step and resumed ends
    with the same weights."""
    first = tr.train_beyond_range(_config(model_path, layout, tmp_path / "a" / "r.pt", **LEARNS))
    again = tr.train_beyond_range(_config(model_path, layout, tmp_path / "b" / "r.pt", **LEARNS))
    pipe = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    head_a, meta = br.load_beyond_range(first, pipe.module.completion, model_path)
    assert_same_weights(head_a, br.load_beyond_range(again, pipe.module.completion, model_path)[0])
    history = torch.load(first.with_name(first.name + ".last.pt"), weights_only=True)["history"]
    assert len(history) == 20 and history[0][0] == pytest.approx(np.log(2), abs=1e-4)
    assert np.median([h[0] for h in history[-10:]]) < 0.8 * np.log(2)
    trained = meta["trained"]
    assert trained["steps"] == 20 and 0 < trained["beyond_share_last_100"] < 1 and trained["accuracy_last_100"] > 0.5

    out = tmp_path / "c" / "r.pt"
    restore = interrupt_at_call(monkeypatch, tr.F, "binary_cross_entropy_with_logits")
    with pytest.raises(KeyboardInterrupt):
        tr.train_beyond_range(_config(model_path, layout, out, **LEARNS))
    restore()
    assert not out.exists()
    with pytest.raises(CheckpointError, match="other settings"):
        tr.train_beyond_range(_config(model_path, layout, out, **{**LEARNS, "sensor_range_m": 2.0}), resume=True)
    resumed = tr.train_beyond_range(_config(model_path, layout, out, **LEARNS), resume=True)
    assert_same_weights(head_a, br.load_beyond_range(resumed, pipe.module.completion, model_path)[0])


def test_classifier_files_are_checked(model_path, layout, tmp_path):
    trained = tr.train_beyond_range(_config(model_path, layout, tmp_path / "r.pt", steps=2))
    pipe = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    other = tiny_model_file(tmp_path / "other.pt", 77)
    with pytest.raises(CheckpointError, match="another checkpoint"):
        br.load_beyond_range(trained, pipe.module.completion, other)
    with pytest.raises(CheckpointError, match="another checkpoint"):
        beyond_range_source(trained, other)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(trained.read_bytes()[:500])
    with pytest.raises(CheckpointError, match="cut.pt.*(truncated|corrupt)"):
        br.load_beyond_range(cut, pipe.module.completion)
    with pytest.raises(CheckpointError, match="missing.pt: beyond-range classifier file not found.*--no-range-floor"):
        beyond_range_source(tmp_path / "missing.pt", model_path)
    bound = save_checkpoint(tmp_path / "bound.pt", {"format": "pdcmap-lower-bound", "version": 1})
    with pytest.raises(CheckpointError, match="not a pdcmap beyond-range classifier"):
        br.load_beyond_range(bound, pipe.module.completion)
    source = beyond_range_source(trained, model_path)
    frame = toy_sequence(1, seed=4)[0]
    p = source.probability(0, frame)
    assert p.shape == frame.depth.shape and np.all((p >= 0) & (p <= 1))
    assert source.probability(0, frame) is p  # one pass per frame, shared by the maps


def test_the_shipped_classifier_fits_the_shipped_model():
    """``"default"`` loads the shipped classifier for the shipped model (the file records
    the model's SHA-256); on a synthetic frame of the training generator's style it calls
    the far wall's holes far and the near box's holes near."""
    source = beyond_range_source("default")
    seq = InMemorySequence([toy_frame_far()], name="far")
    p = source.probability(0, seq[0])
    frame = seq[0]
    holes = frame.depth <= 0
    far = holes & (frame.depth_gt > 6.0)
    near = holes & (frame.depth_gt < 3.0)
    assert far.any() and near.any()
    assert np.median(p[far]) > np.median(p[near])


def toy_frame_far():
    """A 320x240 frame: a back wall at 9 m (beyond the 6 m range, a hole) behind a box at
    1.5 m whose middle is a hole too (a dark material), the floor measured up to 6 m."""
    from pdcmap.data.frame import Frame, Intrinsics

    h, w = 240, 320
    f = 0.85 * w
    intr = Intrinsics(fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    ry = (v - intr.cy) / f
    truth = np.full((h, w), 9.0)
    floor = ry > 1.2 / 9.0  # the floor 1.2 m below the camera meets the wall at 9 m
    truth[floor] = 1.2 / ry[floor]
    box = (v > 90) & (v < 170) & (u > 120) & (u < 200)
    truth[box] = 1.5
    rng = np.random.default_rng(0)
    rgb = np.empty((h, w, 3), np.uint8)
    rgb[...] = (150, 150, 140)
    rgb[floor] = (110, 90, 70)
    rgb[box] = (40, 40, 45)
    rgb = np.clip(rgb + rng.normal(0, 4, rgb.shape), 0, 255).astype(np.uint8)
    depth = np.where(truth <= 6.0, truth, 0.0).astype(np.float32)
    depth[(v > 110) & (v < 150) & (u > 140) & (u < 180)] = 0.0
    return Frame(rgb=rgb, depth=depth, T_WC=np.eye(4), timestamp=0.0, intrinsics=intr,
                 depth_gt=truth.astype(np.float32), index=0)


def test_train_range_command_writes_the_classifier(model_path, layout, tmp_path, capsys):
    cfg = tmp_path / "range.yaml"
    cfg.write_text(f"checkpoint: {model_path}\ntrain: [{layout}]\nsteps: 2\nbatch_size: 2\ncrop: [32, 48]\n"
                   f"max_samples: 12\nthreads: 1\nworkers: 0\nsensor_range_m: {RANGE}\n")
    out = tmp_path / "heads" / "r.pt"
    assert cli_main(["train-range", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 0
    assert f"trained beyond-range classifier: {out}" in capsys.readouterr().out
    assert CompletionPipeline.from_checkpoint(model_path, beyond_range=out).range_head is not None
    cfg.write_text(f"checkpoint: {model_path}\ntrain: [{layout}]\nsensor_range_m: -1\n")
    assert cli_main(["train-range", "--config", str(cfg), "--out", str(tmp_path / "x.pt")]) == 2
    assert "sensor_range_m must be positive" in capsys.readouterr().err


def test_the_bundled_configuration_loads():
    cfg = tr.load_beyond_range_train_config(Path(tr.__file__).parents[1] / "configs" / "beyond_range.yaml")
    assert cfg == tr.BeyondRangeTrainConfig(out="runs/beyond_range/default.range.pt", progress=cfg.progress)
