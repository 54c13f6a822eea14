"""Training: bit-exact resumption, run folders, staged training, the frozen variant, the
command line, and DistributedDataParallel with two CPU processes on gloo."""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
import yaml

from completion_toy import (  # noqa: F401
    one_thread,
    tiny_model_config,
    tiny_train_config,
    toy_datasets,
    write_toy_layout,
)
from pdcmap.completion.checkpoint import load_checkpoint
from pdcmap.completion.config import DataConfig, LossConfig, StageConfig, TrainConfig, load_train_config
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.completion.train import Trainer, TrainingInterrupted
from pdcmap.config import to_dict
from pdcmap.errors import CheckpointError, ConfigError

pytestmark = pytest.mark.usefixtures("one_thread")
HERE = Path(__file__).resolve().parent


def _weights(path):
    return load_checkpoint(path)["networks"]


def _same(a, b):
    return all(torch.equal(a[n][k], b[n][k]) for n in a for k in a[n])


def test_resumed_run_is_bit_identical(tmp_path):
    train, val = toy_datasets()
    full = Trainer(tiny_train_config(tmp_path / "full"), train_data=train, val_data=val).run()
    cfg = tiny_train_config(tmp_path / "cut")
    # Killed after step 3 (checkpoint at step 2), then after step 5 (inside the
    # completion stage; checkpoint at step 4), then run to the end.
    with pytest.raises(TrainingInterrupted):
        Trainer(cfg, stop_after_steps=3, train_data=train, val_data=val).run()
    with pytest.raises(TrainingInterrupted):
        Trainer(cfg, resume=True, stop_after_steps=3, train_data=train, val_data=val).run()
    assert load_checkpoint(tmp_path / "cut" / "last.pt")["state"]["progress"]["global_step"] == 4
    cut = Trainer(cfg, resume=True, train_data=train, val_data=val).run()
    assert _same(_weights(full), _weights(cut))
    last = load_checkpoint(tmp_path / "cut" / "last.pt", kind="training")
    assert last["state"]["progress"]["global_step"] == 4 + 4  # aux and completion: 1 epoch of 4 steps
    # The log has no duplicated rows from the redone steps.
    with open(tmp_path / "cut" / "log.csv") as fh:
        rows = [(r["step"], r["split"], r["name"]) for r in csv.DictReader(fh)]
    assert len(rows) == len(set(rows))
    with open(tmp_path / "full" / "log.csv") as fh:
        assert len(rows) == len(list(csv.DictReader(fh)))
    # The model checkpoint carries the validation metrics of its best epoch.
    meta = load_checkpoint(cut)["metadata"]
    assert {"rmse", "hole_rmse", "ause_rmse", "calib_1sigma"} <= set(meta["best_metrics"])
    pipe = CompletionPipeline.from_checkpoint(cut)
    assert pipe.config.width == 8


def test_run_folder_protection_and_resume_errors(tmp_path):
    train, val = toy_datasets()
    cfg = tiny_train_config(tmp_path / "run", completion=StageConfig(epochs=1, lr=1e-3))
    with pytest.raises(CheckpointError, match="nothing to resume"):
        Trainer(cfg, resume=True, train_data=train, val_data=val)
    with pytest.raises(TrainingInterrupted):
        Trainer(cfg, stop_after_steps=2, train_data=train, val_data=val).run()
    with pytest.raises(ConfigError, match="--resume"):
        Trainer(cfg, train_data=train, val_data=val)
    other = tiny_train_config(tmp_path / "run", model=tiny_model_config(width=12))
    with pytest.raises(CheckpointError, match="another architecture"):
        Trainer(other, resume=True, train_data=train, val_data=val)


def test_frozen_variant_trains_only_the_uncertainty_decoder(tmp_path):
    train, val = toy_datasets()
    depth_only = tiny_train_config(tmp_path / "depth_only", completion=StageConfig(epochs=1, lr=1e-3),
                                   loss=LossConfig(mode="depth_only"))
    base = Trainer(depth_only, train_data=train, val_data=val).run()
    frozen_cfg = tiny_train_config(tmp_path / "frozen", model=tiny_model_config(variant="frozen"),
                                   init_from=str(base), completion=StageConfig(epochs=1, lr=1e-2))
    frozen = Trainer(frozen_cfg, train_data=train, val_data=val).run()
    a, b = _weights(base)["completion"], _weights(frozen)["completion"]
    for k in a:
        if k.startswith(("encoder.", "depth_decoder.")):
            assert torch.equal(a[k], b[k]), k
    assert any(not torch.equal(a[k], b[k]) for k in a if k.startswith("sigma_decoder."))
    # Auxiliary networks come from the depth-only model.
    assert _same({"n": _weights(base)["normals"]}, {"n": _weights(frozen)["normals"]})
    with pytest.raises(ConfigError, match="init_from"):
        from pdcmap.config import from_dict

        from_dict(TrainConfig, {"model": {"variant": "frozen"}})


def test_completion_needs_auxiliary_networks(tmp_path):
    with pytest.raises(ConfigError, match="normal and boundary"):
        Trainer(tiny_train_config(tmp_path / "r", aux=StageConfig(epochs=0)), train_data=toy_datasets()[0])


def test_command_line_train_and_resume(tmp_path):
    from pdcmap.cli import train as train_cli

    data = tmp_path / "data"
    write_toy_layout(data / "train" / "seq0", n=6, seed=0)
    write_toy_layout(data / "val" / "seq1", n=2, seed=1)
    cfg = tiny_train_config(tmp_path / "run", data=DataConfig(root=str(data), size=[32, 48]))
    values = to_dict(cfg)
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(values))
    assert load_train_config(cfg_path) == cfg

    parser = argparse.ArgumentParser()
    train_cli.add_parser(parser.add_subparsers())

    def run(*argv):
        args = parser.parse_args(["train", *argv])
        return args.func(args)

    assert run("--config", str(cfg_path), "--stop-after-steps", "3") == 130
    with pytest.raises(CheckpointError, match="seed"):
        run("--config", str(cfg_path), "--resume", "--seed", "7")
    assert run("--config", str(cfg_path), "--resume") == 0
    assert (tmp_path / "run" / "model.pt").is_file() and (tmp_path / "run" / "config.yaml").is_file()
    # --seed draws the same recipe again: recorded in the run's config, other weights.
    assert run("--config", str(cfg_path), "--seed", "7", "--out-dir", str(tmp_path / "run7")) == 0
    assert yaml.safe_load((tmp_path / "run7" / "config.yaml").read_text())["seed"] == 7
    assert yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())["seed"] == cfg.seed != 7
    assert not _same(_weights(tmp_path / "run" / "model.pt"), _weights(tmp_path / "run7" / "model.pt"))
    with pytest.raises(SystemExit):
        run("--config", str(cfg_path), "--seed", "-1")
    bad = tmp_path / "bad.yaml"
    bad.write_text("completion: {epochz: 3}\n")
    with pytest.raises(ConfigError, match="epochz"):
        run("--config", str(bad))


def test_ddp_two_cpu_processes(tmp_path):
    script = tmp_path / "ddp_train.py"
    script.write_text(textwrap.dedent(f"""
        import os, sys, torch
        sys.path.insert(0, {str(HERE)!r})
        torch.set_num_threads(1)
        from completion_toy import tiny_train_config, toy_datasets
        from pdcmap.completion.config import StageConfig
        from pdcmap.completion.train import Trainer
        train, val = toy_datasets(n_train=8)
        cfg = tiny_train_config({str(tmp_path / 'run')!r}, completion=StageConfig(epochs=1, lr=1e-3))
        t = Trainer(cfg, train_data=train, val_data=val)
        t.run()
        flat = torch.cat([p.detach().flatten() for n in ('normals', 'completion') for p in t.nets[n].parameters()])
        torch.save(flat, {str(tmp_path)!r} + f"/rank{{os.environ['RANK']}}.pt")
    """))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes=1",
                           "--nproc_per_node=2", str(script)], capture_output=True, text=True, timeout=300,
                          env=env, cwd=str(tmp_path))
    assert proc.returncode == 0, proc.stderr[-3000:]
    w0, w1 = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    assert torch.equal(w0, w1)  # gradients were averaged: the replicas stayed identical
    last = load_checkpoint(tmp_path / "run" / "last.pt", kind="training")
    # 8 frames, batch 2 per process, 2 processes: 2 steps per epoch, aux + completion.
    assert last["state"]["progress"]["global_step"] == 4 and last["state"]["world"] == 2
    assert (tmp_path / "run" / "model.pt").is_file()


def test_non_finite_steps_are_skipped_then_fatal(tmp_path, monkeypatch):
    import pdcmap.completion.train as T
    from pdcmap.completion.loss import CompletionLoss

    train, val = toy_datasets()
    real = CompletionLoss.forward
    calls = {"n": 0}

    def flaky(self, depth, sigma, depth_gt):
        calls["n"] += 1
        total, parts = real(self, depth, sigma, depth_gt)
        return (total * float("nan") if calls["n"] == 1 else total), parts

    monkeypatch.setattr(CompletionLoss, "forward", flaky)
    cfg = tiny_train_config(tmp_path / "a", completion=StageConfig(epochs=1, lr=1e-3))
    model = Trainer(cfg, train_data=train, val_data=val).run()
    for net in _weights(model).values():
        assert all(torch.isfinite(v).all() for v in net.values() if v.is_floating_point())
    monkeypatch.setattr(CompletionLoss, "forward", lambda self, d, s, g: (d.sum() * float("nan"), {}))
    monkeypatch.setattr(T, "MAX_BAD_STEPS", 3)
    with pytest.raises(FloatingPointError, match="3 consecutive"):
        Trainer(tiny_train_config(tmp_path / "b"), train_data=train, val_data=val).run()


@pytest.mark.parametrize("path", sorted(p for p in (Path(__file__).resolve().parents[2] / "pdcmap" / "configs").glob("*.yaml")
                                        # train-residual's, train-bound's and train-range's: test_residual.py,
                                        # test_bound.py, test_beyond_range.py
                                        if not p.name.startswith(("residual", "bound", "beyond_range"))),
                         ids=lambda p: p.name)
def test_bundled_training_configs_load(path):
    """Every configuration the project ships parses, and one that starts from a checkpoint
    names a file that is there (the shipped model)."""
    cfg = load_train_config(path)
    root = Path(__file__).resolve().parents[2]
    for ref in (cfg.init_from, cfg.aux_from):
        if ref.startswith("pdcmap/"):
            assert (root / ref).is_file(), f"{path.name}: {ref} is missing"


def test_laplace_fine_tune_from_a_gaussian_model(tmp_path):
    # The route of pdcmap/configs/finetune_laplace.yaml: a model trained with the Gaussian
    # NLL, its completion network fine-tuned with the Laplace likelihood of the log depth.
    train, val = toy_datasets()
    base = Trainer(tiny_train_config(tmp_path / "base"), train_data=train, val_data=val).run()
    cfg = tiny_train_config(tmp_path / "laplace", init_from=str(base), aux=StageConfig(epochs=0),
                            loss=LossConfig(mode="laplace", lambda_teacher=0.0))
    tuned = Trainer(cfg, train_data=train, val_data=val).run()
    ckpt = load_checkpoint(tuned)
    assert ckpt["train_config"]["loss"]["mode"] == "laplace"
    a, b = _weights(base), _weights(tuned)
    assert _same({"n": a["normals"], "b": a["boundaries"]}, {"n": b["normals"], "b": b["boundaries"]})
    assert not _same({"c": a["completion"]}, {"c": b["completion"]})
    frame = val.frame(0)
    depth, sigma = CompletionPipeline.from_checkpoint(tuned).complete(frame.rgb, frame.depth)
    hole = frame.depth <= 0
    assert hole.any() and torch.isfinite(torch.as_tensor(depth)).all()
    assert (sigma[hole] > 0).all() and (depth[hole] > 0).all()
