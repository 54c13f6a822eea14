"""benchmarks/device_train.py in a tiny configuration on CPU, without Open3D (issue 12)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from pdcmap.completion.checkpoint import load_checkpoint
from pdcmap.completion.config import load_train_config
from pdcmap.completion.methods import complete_frame, load_method
from pdcmap.completion.train import LAST, TrainingInterrupted, train
from pdcmap.data import raycast

ROOT = Path(__file__).resolve().parents[2]

TINY = """\
seed: 0
data: {size: [32, 48], workers: 0}
model: {width: 4, normals_width: 4, boundary_width: 4, bc_width: 4, aux_downsample: 1, image_width: 48}
aux: {epochs: 1, lr: 0.002, warmup_steps: 1, size: [32, 48]}
completion: {epochs: 1, lr: 0.001, warmup_steps: 1, size: [32, 48]}
finetune: {epochs: 0}
batch_size: 2
checkpoint_every: 1
log_every: 1
tensorboard: false
progress: false
"""


def _script():
    spec = importlib.util.spec_from_file_location("device_train", ROOT / "benchmarks" / "device_train.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def tiny_config(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


ARGS = ["--train-scenes", "1", "--val-scenes", "1", "--frames", "3", "--heldout-frames", "2",
        "--size", "64x48", "--workers", "1", "--device", "cpu", "--eval-reserve-s", "5"]


@pytest.mark.slow
def test_the_whole_run_without_open3d_brings_back_a_model_and_its_scores(tmp_path, tiny_config, monkeypatch):
    monkeypatch.setattr(raycast, "open3d_available", lambda: False)  # as on the GPU machine
    mod = _script()
    out = tmp_path / "out"
    assert mod.main(["--out", str(out), "--work", str(tmp_path / "work"), "--config", str(tiny_config),
                     "--minutes", "10", *ARGS]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.yaml", "eval.md", "log.csv", "model.pt",
                                                      "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["raycaster"] == "numba" and summary["finished"] and summary["model_from"] == "model.pt"
    for name in ("device", "shipped", "nearest"):
        assert np.isfinite(summary["heldout"][name]["holes"])
    assert (out / "model.pt").stat().st_size < 16 * 2 ** 20  # what the device tool brings back
    ckpt = load_checkpoint(out / "model.pt", kind="model")
    assert ckpt["model_config_obj"].width == 4
    # The brought-back model completes a frame of the held-out sequences it was scored on.
    from pdcmap.data.open import open_sequence

    seq = open_sequence(next((tmp_path / "work" / "heldout").iterdir()))
    f = seq[0]
    depth, sigma = complete_frame(load_method("network", out / "model.pt"), f.rgb, f.depth)
    assert depth.shape == f.depth.shape and np.all(np.isfinite(depth)) and np.all(sigma > 0)


def test_a_deadline_keeps_the_last_checkpoint_as_a_model(tmp_path, tiny_config):
    """Stopped at the deadline (here at once, on resuming an interrupted run), the run's
    last state is exported as a model checkpoint that the completion loads."""
    from pdcmap.completion.dataset import make_dataset

    mod = _script()
    root = make_dataset(tmp_path / "data", 1, 1, 0, 6, size=(64, 48), seed=100000, progress=False)
    config = load_train_config(tiny_config, {"out_dir": str(tmp_path / "run"), "device": "cpu"})
    config.data.root = str(root)
    with pytest.raises(TrainingInterrupted):
        train(config, stop_after_steps=1)  # checkpoint_every 1: last.pt is there
    assert (tmp_path / "run" / LAST).is_file()
    path, finished, source = mod.train_until(config, 0.0)  # 5 of its 6 steps left
    assert not finished and source == LAST and path.name == "model.pt"
    ckpt = load_checkpoint(path, kind="model")
    assert ckpt["kind"] == "model" and ckpt["metadata"]["final"] is False
    rgb = np.zeros((48, 64, 3), np.uint8)
    depth = np.full((48, 64), 2.0, np.float32)
    depth[10:20, 10:30] = 0.0
    d, s = complete_frame(load_method("network", path), rgb, depth)
    assert d.shape == depth.shape and np.all(d[10:20, 10:30] > 0)
