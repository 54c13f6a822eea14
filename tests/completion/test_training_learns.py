"""Training learns, keeps the best epoch, and follows its learning-rate schedule.

One short run on the toy frames (tests/completion/completion_toy.py), read back from what
a user sees: ``log.csv`` (validation metrics per epoch, the learning rate per step) and
the checkpoints (``best.pt``, ``model.pt``).
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict

import pytest
import torch

from completion_toy import one_thread, tiny_train_config, toy_datasets  # noqa: F401
from pdcmap.completion.checkpoint import load_checkpoint
from pdcmap.completion.config import StageConfig
from pdcmap.completion.train import Trainer

pytestmark = pytest.mark.usefixtures("one_thread")

LR = 3e-3
MIN_LR_FACTOR = StageConfig().min_lr_factor  # 0.05
STEPS_PER_EPOCH = 4  # 8 training frames, batch 2
SELECT = "rmse"
# aux: 8 epochs = 32 steps, warm-up 3 steps. completion: 3 epochs = 12 steps; its 5 warm-up
# steps are capped at a tenth of the stage (1 step). finetune: 1 epoch at a learning rate
# that wrecks the model, so the last epoch is not the best one.
STAGES = {
    "aux": StageConfig(epochs=8, lr=LR, warmup_steps=3),
    "completion": StageConfig(epochs=3, lr=LR, warmup_steps=5),
    "finetune": StageConfig(epochs=1, lr=0.1, warmup_steps=1),
}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("learns")
    train_data, val_data = toy_datasets(n_train=8, n_val=2)
    cfg = tiny_train_config(out / "run", log_every=1, select_metric=SELECT, **STAGES)
    threads = torch.get_num_threads()  # the Trainer sets cfg.threads = 1 for the process
    try:
        model = Trainer(cfg, train_data=train_data, val_data=val_data).run()
    finally:
        torch.set_num_threads(threads)
    with open(out / "run" / "log.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # val[stage][epoch][metric] and lr[stage] = [(global step, lr), ...]
    val: dict[str, dict[int, dict[str, float]]] = defaultdict(lambda: defaultdict(dict))
    lr: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for r in rows:
        if r["split"] == "val":
            val[r["stage"]][int(r["epoch"])][r["name"]] = float(r["value"])
        elif r["name"] == "lr":
            lr[r["stage"]].append((int(r["step"]), float(r["value"])))
    return {"out": out, "model": model, "val": val, "lr": lr, "train_data": train_data, "val_data": val_data}


def test_validation_loss_goes_down(trained):
    val = trained["val"]
    assert sorted(val["aux"]) == list(range(8)) and sorted(val["completion"]) == [0, 1, 2]
    aux = [val["aux"][e]["loss"] for e in range(8)]
    assert aux[-1] < 0.6 * aux[0]  # normals and boundaries: 2.45 -> 0.77 here
    completion = [val["completion"][e] for e in range(3)]
    assert completion[-1]["loss"] < completion[0]["loss"]
    assert completion[-1]["rmse"] < completion[0]["rmse"]
    # The wrecking finetune epoch is visibly worse: the best epoch is not the last one.
    assert val["finetune"][0][SELECT] > min(e[SELECT] for e in completion)


def test_saved_model_is_the_best_epoch(trained):
    val = trained["val"]
    # The best epoch by select_metric, over both completion stages (stage 1 = completion,
    # stage 2 = finetune in the run's stage list aux, completion, finetune).
    candidates = [((1, e), m) for e, m in val["completion"].items()] + [((2, e), m) for e, m in val["finetune"].items()]
    (best_stage, best_epoch), best_row = min(candidates, key=lambda c: c[1][SELECT])
    meta = load_checkpoint(trained["model"])["metadata"]
    assert meta["best_completion_epoch"] == [best_stage, best_epoch]
    assert meta["select_metric"] == SELECT
    for name, value in best_row.items():  # the log keeps 6 significant digits
        assert meta["best_metrics"][name] == pytest.approx(value, rel=1e-5, abs=1e-9), name
    # model.pt holds best.pt's networks.
    best, model = load_checkpoint(trained["out"] / "run" / "best.pt"), load_checkpoint(trained["model"])
    for net in ("normals", "boundaries", "completion", "bc"):
        for k, v in best["networks"][net].items():
            assert torch.equal(v, model["networks"][net][k]), f"{net}.{k}"
    # Reload model.pt and validate it again: the best epoch's numbers, not the last epoch's.
    again = Trainer(tiny_train_config(trained["out"] / "reload", init_from=str(trained["model"])),
                    train_data=trained["train_data"], val_data=trained["val_data"]).validate("completion")
    for name in ("loss", "rmse", "hole_rmse", "mae", "ause_rmse", "calib_1sigma"):
        assert again[name] == pytest.approx(meta["best_metrics"][name], rel=1e-6), name
    last = val["finetune"][0]
    assert abs(again[SELECT] - last[SELECT]) > 0.01 * last[SELECT]


def _expected_lr(k: int, stage: StageConfig, total: int) -> float:
    """The documented schedule after ``k`` optimiser steps of a stage of ``total`` steps:
    linear warm-up to ``lr`` over W steps (W = warmup_steps, at most a tenth of the stage),
    then a half cosine from ``lr`` down to ``lr * min_lr_factor`` at the stage's end."""
    w = min(stage.warmup_steps, max(1, total // 10))
    if k < w:
        return stage.lr * (k + 1) / w
    t = (k - w) / (total - w)
    return stage.lr * (stage.min_lr_factor + (1 - stage.min_lr_factor) * (1 + math.cos(math.pi * t)) / 2)


def test_learning_rate_schedule(trained):
    lr = trained["lr"]
    for name, stage in STAGES.items():
        rows = lr[name]
        total = stage.epochs * STEPS_PER_EPOCH
        first = rows[0][0]
        assert [s - first + 1 for s, _ in rows] == list(range(1, total + 1)), name  # one row per step
        for step, value in rows:
            k = step - first + 1  # the lr after k steps (the one the next step uses)
            assert value == pytest.approx(_expected_lr(k, stage, total), rel=1e-5), (name, k)
    # The same numbers by hand. aux, 32 steps, warm-up W = 3: after step 1 the lr is 2/3 of
    # the peak, after step 2 the peak, the cosine then starts at the peak (t = 0) and ends
    # at 5 % of it; half-way through the cosine (k = 3 + 29 / 2) it is (1 + 0.05) / 2.
    aux = dict((s, v) for s, v in lr["aux"])
    assert aux[1] == pytest.approx(2e-3, rel=1e-5)
    assert aux[2] == pytest.approx(3e-3, rel=1e-5) and aux[3] == pytest.approx(3e-3, rel=1e-5)
    assert aux[32] == pytest.approx(0.05 * 3e-3, rel=1e-5)
    assert aux[17] > 0.525 * 3e-3 > aux[18]  # k = 17.5 is the cosine's midpoint
    # completion, 12 steps: warm-up capped at 1 step, so the peak comes after step 1.
    comp = [v for _, v in lr["completion"]]
    assert comp[0] == pytest.approx(3e-3, rel=1e-5) and comp[-1] == pytest.approx(1.5e-4, rel=1e-5)
    assert all(a > b for a, b in zip(comp, comp[1:]))  # strictly decaying
    # Every stage starts its own schedule (a fresh optimiser): finetune peaks at its own lr.
    assert lr["finetune"][0][1] == pytest.approx(0.1, rel=1e-5)
