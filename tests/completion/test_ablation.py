"""The ablation of the paper's Table I: the shipped configurations are consistent, the
four variants train and are reported side by side, and (iv) keeps the depth-only
model's encoder and depth decoder."""

from __future__ import annotations

import json
import math
import shutil

import pytest
import torch

from completion_toy import one_thread, toy_datasets, toy_sequence  # noqa: F401
from pdcmap.completion.ablation import (
    CONFIG_DIR,
    DEPTH_ONLY,
    VARIANTS,
    AblationScale,
    ablation_configs,
    run_ablation,
    train_run,
)
from pdcmap.completion.checkpoint import load_checkpoint
from pdcmap.completion.evaluate import CompletionEvalConfig as EvaluationConfig
from pdcmap.errors import ConfigError

pytestmark = pytest.mark.usefixtures("one_thread")

# c = 64 / 48 -> 8 / 6 on 64x48 toy frames, 32x48 crops, batch 2: 2 steps per run.
TINY = AblationScale(width_scale=0.125, crop=[32, 48], batch_size=2, image_width=64)


def _tiny_configs(runs_dir):
    return ablation_configs(scale=TINY, runs_dir=runs_dir, progress=False, tensorboard=False, threads=1)


def test_ablation_trains_four_variants_and_keeps_frozen_weights(tmp_path):
    configs = _tiny_configs(tmp_path / "runs")
    assert {c.model.width for k, c in configs.items() if k != "i"} == {6} and configs["i"].model.width == 8
    train, val = toy_datasets(n_train=4, n_val=1)
    result = run_ablation(configs, [toy_sequence(1, seed=5)], EvaluationConfig(), progress=False,
                          train_data=train, val_data=val, log=lambda *_: None)

    assert list(result.rows) == [v.key for v in VARIANTS]
    assert result.rows["i"]["label"] == "(i) two decoders, c=8" and result.rows["iii"]["label"].endswith("c=6")
    for row in result.rows.values():
        assert row["steps"] == 2 and row["params"] > 0 and math.isfinite(row["train_seconds"])
        for region in ("holes", "all"):
            m = row[region]
            for key in ("rmse", "mae", "delta_1.25", "ause_rmse", "ause_rmse_random", "calib_1sigma",
                        "calib_2sigma"):
                assert math.isfinite(m[key]), (row["label"], region, key)
            assert m["n_pixels"] > 0
    rows = result.rows
    assert rows["i"]["params"] > rows["iii"]["params"] > rows["ii"]["params"]  # c=64 > c=48; one decoder fewer
    assert rows["iv"]["params"] == rows["iii"]["params"] > rows["iv"]["trained_params"] > 0

    # (iv): encoder and depth decoder exactly the depth-only model's; the sigma decoder trained.
    base = load_checkpoint(tmp_path / "runs" / "ablation_depth_only_c48" / "model.pt")["networks"]["completion"]
    frozen = load_checkpoint(tmp_path / "runs" / "ablation_frozen_c48" / "model.pt")["networks"]["completion"]
    kept = [k for k in base if k.startswith(("encoder.", "depth_decoder."))]
    assert kept and all(torch.equal(base[k], frozen[k]) for k in kept)
    sigma = [k for k in base if k.startswith("sigma_decoder.") and base[k].is_floating_point()]
    assert any(not torch.equal(base[k], frozen[k]) for k in sigma)
    assert result.frozen_check

    written = result.write(tmp_path / "out")
    md = (tmp_path / "out" / "ablation.md").read_text()
    assert all(row["label"] in md for row in rows.values()) and "identical to the depth-only model's: yes" in md
    data = json.loads((tmp_path / "out" / "ablation.json").read_text())
    assert set(data["variants"]) == {"i", "ii", "iii", "iv"} and data["frozen_encoder_and_depth_decoder_unchanged"]
    assert data["depth_only_model"]["steps"] == 2 and "depth-only model" in md
    assert "eval/results.json" in written

    # A finished run is reused; the same folder with another configuration is refused.
    _, what = train_run(configs["iii"], train, val, log=lambda *_: None)
    assert what == "reused"
    other = _tiny_configs(tmp_path / "runs")["iii"]
    other.completion.lr *= 2
    with pytest.raises(ConfigError, match="another configuration"):
        train_run(other, train, val, log=lambda *_: None)


def test_ablation_configs_must_agree(tmp_path):
    configs = ablation_configs()
    assert configs["iv"].init_from.endswith("ablation_depth_only_c48/model.pt")
    assert {c.aux_from for c in configs.values()} == {"pdcmap/models/default.pt"}
    assert (configs["i"].model.width, configs["iii"].model.width) == (64, 48)
    assert configs[DEPTH_ONLY].loss.mode == "depth_only"
    for f in CONFIG_DIR.glob("ablation_*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    path = tmp_path / "ablation_shared_decoder_c48.yaml"
    path.write_text(path.read_text().replace("seed: 0", "seed: 1"))
    with pytest.raises(ConfigError, match="seed"):
        ablation_configs(tmp_path)
    assert AblationScale(width_scale=0.25).width(48) == 12
    with pytest.raises(ConfigError):
        AblationScale(width_scale=0)


def test_ablation_command_line(tmp_path, monkeypatch, capsys):
    from pdcmap import cli

    monkeypatch.setattr(cli, "COMMANDS", ["ablation"])
    args = cli.build_parser().parse_args(["ablation", "--out", str(tmp_path), "--crop", "64x96",
                                          "--width-scale", "0.25"])
    assert args.crop == [64, 96] and args.width_scale == 0.25
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["ablation", "--out", str(tmp_path), "--crop", "64"])
    capsys.readouterr()
    # Configurations that disagree fail with one line, before anything trains.
    for f in CONFIG_DIR.glob("ablation_*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    path = tmp_path / "ablation_two_decoders_c48.yaml"
    path.write_text(path.read_text().replace("batch_size: 4", "batch_size: 2"))
    assert cli.main(["ablation", "--out", str(tmp_path / "out"), "--config-dir", str(tmp_path)]) == 2
    assert "batch_size" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
