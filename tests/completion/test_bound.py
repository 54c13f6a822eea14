"""The learned lower bound: the pinball loss, the head, its training (deterministic,
resumable), its file, the pipeline and ``pdcmap complete --bound``."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from completion_toy import (HEAD_LEARNS, assert_same_weights, head_training, interrupt_at_call,  # noqa: F401
                           one_thread, tiny_model_file, toy_layout, toy_sequence)
from pdcmap.cli import main as cli_main
from pdcmap.completion import bound as bd
from pdcmap.completion import train_bound as tb
from pdcmap.completion.checkpoint import save_checkpoint
from pdcmap.completion.completed_io import read_completion
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.errors import CheckpointError, ConfigError

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return tiny_model_file(tmp_path_factory.mktemp("m") / "m.pt", 30)


@pytest.fixture(scope="module")
def layout(tmp_path_factory):
    return toy_layout(tmp_path_factory.mktemp("toy") / "toy")


LEARNS = HEAD_LEARNS


def _config(model_path, layout, out, **kw):
    return tb.BoundTrainConfig(**head_training(model_path, layout, out, **kw))


def _mean_pinball(pipe, head):
    """Mean pinball loss of ``head``'s bounds over the hole pixels of the training frames."""
    pipe.bound_head = head.eval()
    losses = []
    for frame in toy_sequence(6, seed=3):
        depth, _, bounds = pipe.complete_with_bounds(frame.rgb, frame.depth, head.levels)
        holes = (frame.depth <= 0) & (frame.depth_gt > 0)
        for q, lower in bounds.items():
            r = torch.as_tensor(np.log(frame.depth_gt[holes]) - np.log(np.maximum(lower[holes], 1e-2)))
            losses.append(float(bd.pinball_loss(r, torch.zeros(()), q).mean()))
    pipe.bound_head = None
    return float(np.mean(losses))


def test_pinball_loss_is_smallest_at_the_quantile():
    """Over samples of a skewed law, the mean pinball loss of a constant bound is least at
    the empirical q quantile, for each level at once (levels broadcast per channel)."""
    rng = np.random.default_rng(0)
    samples = torch.as_tensor(rng.lognormal(1.0, 0.6, 4000))
    log_true = torch.log(samples)[:, None]
    grid = torch.linspace(-1.0, 3.0, 801)
    levels = torch.tensor([0.05, 0.1, 0.2])
    loss = bd.pinball_loss(log_true[:, :, None], grid[None, None, :], levels[None, :, None]).mean(0)
    best = grid[loss.argmin(1)]
    want = np.quantile(np.log(samples.numpy()), levels.numpy())
    np.testing.assert_allclose(best.numpy(), want, atol=0.01)
    assert float(bd.pinball_loss(torch.tensor(1.0), torch.tensor(1.0), 0.1)) == 0.0


def test_a_fresh_head_gives_its_initial_bound_and_leaves_depth_and_sigma_alone(model_path):
    plain = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    for p in plain.module.parameters():
        p.requires_grad_(False)
    head = bd.LowerBoundHead(plain.module.completion, (0.2, 0.05), b_init=0.4)
    assert head.levels == (0.05, 0.2)
    assert all(p.requires_grad for p in head.parameters())  # all of it trains, not only the new layer
    with_head = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    with_head.bound_head = head.eval()
    frame = toy_sequence(1, seed=9)[0]
    d0, s0 = plain.complete(frame.rgb, frame.depth)
    d1, s1, bounds = with_head.complete_with_bounds(frame.rgb, frame.depth, (0.05, 0.2))
    np.testing.assert_allclose(d1, d0, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(s1, s0, rtol=1e-6, atol=1e-6)
    for q in (0.05, 0.2):
        np.testing.assert_allclose(bounds[q], d0 * np.exp(-0.4), rtol=1e-5)
    with pytest.raises(ValueError, match="levels"):
        with_head.complete_with_bounds(frame.rgb, frame.depth, (0.1,))
    with pytest.raises(ValueError, match="lower-bound head"):
        plain.lower_bound(frame.rgb, frame.depth, 0.1)  # neither a head nor a calibration
    with pytest.raises(ConfigError, match="levels"):
        bd.LowerBoundHead(plain.module.completion, (0.0, 0.7))


def test_training_moves_the_bound_towards_its_level_and_resumes_exactly(model_path, layout, tmp_path,
                                                                        monkeypatch):
    """Training lowers the pinball loss from the fresh head's; it is deterministic, and a
    run killed after a saved step and resumed ends with the same weights."""
    first = tb.train_lower_bound(_config(model_path, layout, tmp_path / "a" / "b.pt", **LEARNS))
    again = tb.train_lower_bound(_config(model_path, layout, tmp_path / "b" / "b.pt", **LEARNS))
    pipe = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    head_a, meta = bd.load_bound(first, pipe.module.completion, model_path)
    assert_same_weights(head_a, bd.load_bound(again, pipe.module.completion, model_path)[0])
    history = torch.load(first.with_name(first.name + ".last.pt"), weights_only=True)["history"]
    assert len(history) == 20
    fresh = bd.LowerBoundHead(pipe.module.completion)
    assert _mean_pinball(pipe, head_a) < 0.9 * _mean_pinball(pipe, fresh)
    assert meta["trained"]["steps"] == 20 and set(meta["trained"]["share_above_bound_last_100"]) == {
        "0.05", "0.1", "0.2"}

    out = tmp_path / "c" / "b.pt"
    restore = interrupt_at_call(monkeypatch, tb, "pinball_loss")
    with pytest.raises(KeyboardInterrupt):
        tb.train_lower_bound(_config(model_path, layout, out, **LEARNS))
    restore()
    assert not out.exists()
    with pytest.raises(CheckpointError, match="other settings"):
        tb.train_lower_bound(_config(model_path, layout, out, **{**LEARNS, "steps": 21}), resume=True)
    resumed = tb.train_lower_bound(_config(model_path, layout, out, **{**LEARNS, "progress": True}), resume=True)
    assert_same_weights(head_a, bd.load_bound(resumed, pipe.module.completion, model_path)[0])


def test_head_files_are_checked(model_path, layout, tmp_path):
    trained = tb.train_lower_bound(_config(model_path, layout, tmp_path / "h.pt", steps=2))
    pipe = CompletionPipeline.from_checkpoint(model_path, calibrated=False)
    other = tiny_model_file(tmp_path / "other.pt", 77)
    with pytest.raises(CheckpointError, match="another checkpoint"):
        bd.load_bound(trained, pipe.module.completion, other)
    with pytest.raises(CheckpointError, match="another checkpoint"):
        CompletionPipeline.from_checkpoint(other, lower_bound=trained)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(trained.read_bytes()[:500])
    with pytest.raises(CheckpointError, match="truncated|corrupt"):
        bd.load_bound(cut, pipe.module.completion)
    with pytest.raises(CheckpointError, match="not found"):
        bd.load_bound(tmp_path / "missing.pt", pipe.module.completion)
    foreign = save_checkpoint(tmp_path / "foreign.pt", {"format": "something else"})
    with pytest.raises(CheckpointError, match="not a pdcmap lower-bound head"):
        bd.load_bound(foreign, pipe.module.completion)
    assert CompletionPipeline.from_checkpoint(model_path, lower_bound=trained).bound_head is not None


def test_complete_writes_the_learned_bound(model_path, layout, tmp_path, capsys):
    head = tb.train_lower_bound(_config(model_path, layout, tmp_path / "h.pt", steps=2))
    out = tmp_path / "comp"
    argv = ["complete", str(layout), "--out", str(out), "--checkpoint", str(model_path), "--bound", str(head),
            "--lower-bound", "0.1", "--no-progress"]
    assert cli_main(argv) == 0
    assert "learned lower bound at q = 0.1" in capsys.readouterr().out
    comp = read_completion(out)
    frame = comp[2]
    lower, depth = frame.extras["lower_bound"], frame.extras["depth_completed"]
    holes = frame.depth <= 0
    assert holes.any() and np.all(lower[holes] <= depth[holes] + 1e-3) and np.all(lower[holes] > 0)
    # resuming with another head is refused; without --lower-bound, --bound is an error
    other = tmp_path / "h2.pt"
    shutil.copy(head, other)
    torch_state = torch.load(other, weights_only=True)
    torch_state["weights"] = {k: v + 1 for k, v in torch_state["weights"].items()}
    save_checkpoint(other, torch_state)
    assert cli_main([*argv[:7], str(other), *argv[8:]]) != 0
    assert "made differently" in capsys.readouterr().err
    assert cli_main(["complete", str(layout), "--out", str(tmp_path / "c2"), "--checkpoint", str(model_path),
                     "--bound", str(head), "--no-progress"]) != 0
    assert "give both" in capsys.readouterr().err


def test_the_shipped_head_fits_the_shipped_model():
    """``lower_bound="default"`` loads the shipped head for the shipped model (the file
    records the model's SHA-256), and its bounds are ordered by level below the depth."""
    pipe = CompletionPipeline.from_checkpoint(None, calibrated=False, lower_bound="default")
    assert pipe.bound_head.levels == bd.LEVELS
    frame = toy_sequence(1, seed=5)[0]
    depth, _, bounds = pipe.complete_with_bounds(frame.rgb, frame.depth, bd.LEVELS)
    holes = frame.depth <= 0
    lows = [bounds[q][holes] for q in bd.LEVELS]
    assert np.all(lows[-1] <= depth[holes] + 1e-4)
    assert np.median(lows[0]) < np.median(lows[1]) < np.median(lows[2])


def test_train_bound_command_writes_the_head(model_path, layout, tmp_path, capsys):
    cfg = tmp_path / "bound.yaml"
    cfg.write_text(f"checkpoint: {model_path}\ntrain: [{layout}]\nsteps: 2\nbatch_size: 2\ncrop: [32, 48]\n"
                   f"max_samples: 12\nthreads: 1\nworkers: 0\n")
    out = tmp_path / "heads" / "h.pt"
    assert cli_main(["train-bound", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 0
    assert f"trained lower-bound head: {out}" in capsys.readouterr().out
    pipe = CompletionPipeline.from_checkpoint(model_path, lower_bound=out)
    assert pipe.bound_head.levels == bd.LEVELS
    cfg.write_text(f"checkpoint: {model_path}\ntrain: [{layout}]\nlevels: [0.7]\n")
    assert cli_main(["train-bound", "--config", str(cfg), "--out", str(tmp_path / "x.pt")]) == 2
    assert "levels must be in (0, 0.5]" in capsys.readouterr().err


def test_the_bundled_configuration_loads():
    cfg = tb.load_bound_train_config(Path(tb.__file__).parents[1] / "configs" / "bound.yaml")
    assert cfg == tb.BoundTrainConfig(out="runs/bound/default.bound.pt", progress=cfg.progress)
