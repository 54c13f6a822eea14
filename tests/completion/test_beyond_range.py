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
from pdcmap.completion.calibration import file_sha256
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


@pytest.fixture(scope="module")
def classifier(model_path, layout, tmp_path_factory):
    """A classifier of the toy model, trained a few steps (its probabilities vary over
    the image, which is what the folder must store)."""
    out = tmp_path_factory.mktemp("r") / "r.pt"
    return tr.train_beyond_range(_config(model_path, layout, out, steps=4))


def test_one_pass_gives_the_completion_and_the_probability(model_path, classifier):
    """``complete_batch_with_beyond_range`` is ``complete_batch`` and
    ``beyond_range_batch`` in one pass of the network, for calibrated sigmas too."""
    pipe = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    source = beyond_range_source(classifier, model_path, pipeline=pipe)
    assert source.pipeline is pipe and source.record["sha256"] == file_sha256(classifier)
    frames = [toy_sequence(1, seed=s)[0] for s in (5, 6)]
    rgbs, depths = [f.rgb for f in frames], [f.depth for f in frames]
    together = pipe.complete_batch_with_beyond_range(rgbs, depths)
    for (d, s, p), (d1, s1), p1 in zip(together, pipe.complete_batch(rgbs, depths), pipe.beyond_range_batch(rgbs, depths)):
        np.testing.assert_allclose(d, d1, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(s, s1, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(p, p1, atol=1e-5)
        assert p.shape == d.shape and p.std() > 0
    with pytest.raises(ValueError, match="no beyond-range classifier"):
        CompletionPipeline.from_checkpoint(model_path).complete_batch_with_beyond_range(rgbs, depths)


def test_a_completion_folder_stores_the_probability_and_maps_read_it(model_path, classifier, layout, tmp_path,
                                                                     monkeypatch):
    """``pdcmap complete`` writes the classifier's probability beside the completion; a
    map built from the folder reads it (no network runs), a map asking for another
    classifier does not; resuming keeps the frames, redoes a damaged image, adds the
    probabilities to a folder written without them, and refuses another classifier's."""
    from pdcmap.completion import completed_io as cio
    from pdcmap.completion.sources import CompletedFolder, StoredBeyondRange
    from pdcmap.data.layout import read_layout
    from pdcmap.errors import DataError
    from pdcmap.evaluation.frame_fusion import range_floor_source
    from pdcmap.evaluation.fusion import FusionConfig

    seq = read_layout(layout)
    pipe = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    source = beyond_range_source(classifier, model_path, pipeline=pipe)
    out = tmp_path / "comp"
    info = {"method": "network", "checkpoint": str(model_path)}
    summary = cio.complete_sequence(seq, pipe, out, info=info, batch_size=2, progress=False, beyond_range=source)
    assert summary.n_computed == len(seq)
    folder = CompletedFolder(out)
    live = [pipe.beyond_range_probability(seq[i].rgb, seq[i].depth) for i in range(len(seq))]
    completed = cio.read_completion(out)
    for i in range(len(seq)):
        stored = completed.load_beyond_range(i)
        assert stored.dtype == np.float32
        np.testing.assert_allclose(stored, live[i], atol=0.5 / 65535 + 1e-6)
    assert completed.load(1).extras["beyond_range"].shape == seq[1].depth.shape

    fusion = FusionConfig(range_classifier=str(classifier), range_classifier_checkpoint=str(model_path))
    monkeypatch.setattr(CompletionPipeline, "from_checkpoint",
                        classmethod(lambda *a, **k: pytest.fail("a network was loaded at map time")))
    stored = range_floor_source(fusion, ["R", "RC"], folder)
    assert isinstance(stored, StoredBeyondRange) and stored.description == source.description
    np.testing.assert_array_equal(stored.probability(2, seq[2]), completed.load_beyond_range(2))
    monkeypatch.undo()
    other = tr.train_beyond_range(_config(model_path, layout, tmp_path / "other.pt", steps=2, seed=9))
    assert folder.beyond_range_for(beyond_range_source(other, model_path).record) is None
    live_source = range_floor_source(FusionConfig(range_classifier=str(other),
                                                  range_classifier_checkpoint=str(model_path)), ["RC"], folder)
    assert not isinstance(live_source, StoredBeyondRange)

    again = cio.complete_sequence(seq, pipe, out, info=info, progress=False, beyond_range=source)
    assert again.n_resumed == len(seq) and again.n_computed == 0
    png = out / cio.BEYOND_DIR / f"{cio.stamps_of(seq)[3]}.png"
    png.write_bytes(png.read_bytes()[:40])
    with pytest.raises(DataError, match=r"beyond_range.*\.png: PNG file is truncated"):
        CompletedFolder(out).beyond_range_for(source.record).probability(3, seq[3])
    mended = cio.complete_sequence(seq, pipe, out, info=info, progress=False, beyond_range=source)
    assert mended.redone == {cio.OUTPUT_DAMAGED: 1}
    with pytest.raises(DataError, match="made differently"):
        cio.complete_sequence(seq, pipe, out, info=info, progress=False,
                              beyond_range=beyond_range_source(other, model_path))

    bare = tmp_path / "bare"
    cio.complete_sequence(seq, pipe, bare, info=info, progress=False)
    assert cio.read_completion(bare).beyond_range is None and not (bare / cio.BEYOND_DIR).exists()
    assert CompletedFolder(bare).beyond_range_for(source.record) is None
    added = cio.complete_sequence(seq, pipe, bare, info=info, progress=False, beyond_range=source)
    assert added.redone == {cio.NO_PROBABILITY: len(seq)}
    np.testing.assert_allclose(cio.read_completion(bare).load_beyond_range(0), live[0], atol=0.5 / 65535 + 1e-6)
    dropped = cio.complete_sequence(seq, pipe, bare, info=info, progress=False)
    assert dropped.n_resumed == len(seq) and not (bare / cio.BEYOND_DIR).exists()
    assert cio.read_completion(bare).beyond_range is None


def test_complete_command_writes_the_probability_unless_told_not_to(model_path, classifier, layout, tmp_path,
                                                                    capsys):
    from pdcmap.completion.completed_io import read_completion

    out = tmp_path / "c"
    assert cli_main(["complete", str(layout), "--out", str(out), "--checkpoint", str(model_path),
                     "--range-classifier", str(classifier), "--no-progress"]) == 0
    assert "and the beyond-range probability" in capsys.readouterr().out
    assert read_completion(out).beyond_range == {"classifier": str(classifier.resolve()),
                                                 "sha256": file_sha256(classifier)}
    out2 = tmp_path / "c2"
    assert cli_main(["complete", str(layout), "--out", str(out2), "--checkpoint", str(model_path),
                     "--no-range-floor", "--no-progress"]) == 0
    assert read_completion(out2).beyond_range is None
    assert cli_main(["complete", str(layout), "--out", str(tmp_path / "c3"), "--method", "nearest",
                     "--range-classifier", str(tmp_path / "missing.pt"), "--no-progress"]) == 2
    assert "missing.pt: beyond-range classifier file not found" in capsys.readouterr().err


def test_a_network_completed_on_the_fly_shares_its_pass_with_the_classifier(model_path, classifier, monkeypatch):
    """Mapping without a completion folder: the classifier is attached to the completion
    network's own pipeline and each frame's probability comes from its completion's
    pass; a classifier of another model runs on its own."""
    from pdcmap.completion.sources import PipelineCompletion
    from pdcmap.evaluation.frame_fusion import range_floor_source
    from pdcmap.evaluation.fusion import FusionConfig

    fusion = FusionConfig(range_classifier=str(classifier), range_classifier_checkpoint=str(model_path))
    frame = toy_sequence(1, seed=8)[0]
    alone = beyond_range_source(classifier, model_path)
    expected_p = alone.probability(0, frame)
    expected_d, expected_s = PipelineCompletion.from_checkpoint(model_path, calibrated=False).complete(0, frame)
    completion = PipelineCompletion.from_checkpoint(model_path, calibrated=False)
    source = range_floor_source(fusion, ["RC"], completion)
    assert source.shared_with is completion and source.pipeline is completion.pipeline
    d, s = completion.complete(0, frame)
    np.testing.assert_allclose(d, expected_d, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(s, expected_s, rtol=1e-5, atol=1e-5)
    monkeypatch.setattr(completion.pipeline, "beyond_range_probability",
                        lambda *a: pytest.fail("the classifier ran a pass of its own"))
    np.testing.assert_allclose(source.probability(0, frame), expected_p, atol=1e-5)
    monkeypatch.undo()
    later = toy_sequence(1, seed=9)[0]  # a frame not completed: its own pass
    np.testing.assert_allclose(source.probability(1, later), alone.probability(1, later), atol=1e-5)

    other_model = tiny_model_file(model_path.parent / "other_model.pt", 5)
    elsewhere = PipelineCompletion.from_checkpoint(other_model, calibrated=False)
    own = range_floor_source(fusion, ["RC"], elsewhere)
    assert own.shared_with is None and own.pipeline is not elsewhere.pipeline
