"""The ``residual`` completion: its features, network, model files, training samples,
loss and training loop, on hand-made frames and a tiny sequence."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from pdcmap.completion.geometric import FACING_WALL, MEASURED, ROOM_PLANE, THIN, GeometryCompletion
from pdcmap.completion.inputs import RES_LOG_GEOMETRY, RES_LOG_NEAREST, RESIDUAL_CHANNELS
from pdcmap.completion.methods import complete_many, load_method, method_names
from pdcmap.completion.networks import ResidualNet
from pdcmap.completion.residual import (ResidualCompletion, ResidualModelConfig, load_residual_model,
                                        nearest_fill, residual_features, save_residual_model)
from pdcmap.completion.train_residual import (REGION_MEASURED, REGION_OTHER, REGION_RANGE, ResidualTrainConfig,
                                              hide_variant, load_residual_train_config, log_depth_nll,
                                              train_residual)
from pdcmap.errors import CheckpointError, ConfigError
from box_rooms import INTR, corridor_frame


def _geometry_inputs(scale: float = 1.0):
    rng = np.random.default_rng(0)
    depth = np.where(rng.random((24, 32)) < 0.7, 2.0 + rng.random((24, 32)), 0.0).astype(np.float32) * scale
    geo = np.where(depth > 0, depth, 3.0 * scale).astype(np.float32)
    sigma = np.where(depth > 0, 0.01, 0.5).astype(np.float32) * scale
    prov = np.where(depth > 0, MEASURED, FACING_WALL).astype(np.int8)
    prov[0, 0] = THIN
    rgb = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    return rgb, depth, geo, sigma, prov


def test_features_layout_and_scale_invariance():
    rgb, depth, geo, sigma, prov = _geometry_inputs()
    x = residual_features(rgb, depth, geo, sigma, prov)
    assert x.shape == (RESIDUAL_CHANNELS, 24, 32) and x.dtype == np.float32 and np.isfinite(x).all()
    assert np.array_equal(x[3], (depth > 0).astype(np.float32))
    # the rule channels are a one-hot code of the hole pixels' rules
    assert np.array_equal(x[10:15].sum(axis=0), (prov > 0).astype(np.float32))
    assert x[10, 0, 0] == 1 and x[13][depth == 0].all()
    # every depth is relative to the frame's own depths: a scene 3x larger looks the same
    y = residual_features(rgb, depth * 3, geo * 3, sigma * 3, prov)
    np.testing.assert_allclose(x, y, atol=1e-5)
    nearest, distance = nearest_fill(depth)
    np.testing.assert_allclose(x[RES_LOG_NEAREST] - x[RES_LOG_GEOMETRY], np.log(nearest / geo), atol=1e-5)
    assert (distance[depth > 0] == 0).all() and (distance[depth == 0] >= 1).all()


def test_untrained_net_returns_mostly_the_geometry_and_keeps_measurements():
    T, truth, face, rgb, raw = corridor_frame(cut_m=4.0)
    geometry = GeometryCompletion()
    result = geometry.complete_detailed(rgb, raw, INTR, T)
    config = ResidualModelConfig(width=4, levels=2, image_width=INTR.width)
    method = ResidualCompletion(config.build(), config)
    z, sigma = method.complete(rgb, raw, intrinsics=INTR, T_WC=T)
    valid = raw > 0
    assert np.array_equal(z[valid], raw[valid].astype(np.float32))
    hole = ~valid
    # a zero head: the estimate is the geometry moved 5 % of the way (in log depth) to the nearest fill
    nearest, _ = nearest_fill(raw.astype(np.float32))
    w = 1.0 / (1.0 + math.exp(3.0))
    expected = np.exp((1 - w) * np.log(result.depth[hole]) + w * np.log(nearest[hole]))
    np.testing.assert_allclose(z[hole], expected, rtol=1e-4)
    assert np.all(sigma[hole] > 0) and np.all(np.isfinite(sigma))
    # the initial scale 0.3 (+0.01) of the Laplace law, as a sigma: sqrt(2) * 0.31 * depth
    np.testing.assert_allclose(sigma[hole] / z[hole], math.sqrt(2) * 0.31, rtol=1e-3)


def test_full_resolution_frames_run_at_the_model_width():
    T, truth, face, rgb, raw = corridor_frame(cut_m=4.0)
    big_rgb = np.repeat(np.repeat(rgb, 2, axis=0), 2, axis=1)
    big_raw = np.repeat(np.repeat(raw, 2, axis=0), 2, axis=1)
    big = type(INTR)(fx=INTR.fx * 2, fy=INTR.fy * 2, cx=INTR.cx * 2 + 0.5, cy=INTR.cy * 2 + 0.5,
                     width=INTR.width * 2, height=INTR.height * 2)
    config = ResidualModelConfig(width=4, levels=2, image_width=160)
    method = ResidualCompletion(config.build(), config)
    z, sigma = method.complete(big_rgb, big_raw, intrinsics=big, T_WC=T)
    assert z.shape == big_raw.shape == sigma.shape and np.isfinite(z).all() and (z > 0).all()


def test_model_file_round_trip_and_damaged_files(tmp_path):
    config = ResidualModelConfig(width=4, levels=2, likelihood="gaussian")
    net = config.build()
    torch.manual_seed(0)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.05 * torch.randn_like(p))
    path = save_residual_model(tmp_path / "r.pt", net, config, {"note": "test"})
    loaded, loaded_config, meta = load_residual_model(path)
    assert loaded_config == config and meta["note"] == "test"
    x = torch.randn(1, RESIDUAL_CHANNELS, 16, 16)
    with torch.no_grad():
        for a, b in zip(net.eval()(x), loaded(x)):
            assert torch.equal(a, b)
    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="cut.pt"):
        load_residual_model(tmp_path / "cut.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_residual_model(tmp_path / "missing.pt")
    torch.save({"format": "something else"}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a pdcmap residual model"):
        load_residual_model(tmp_path / "foreign.pt")


def test_method_by_name(tmp_path):
    config = ResidualModelConfig(width=4, levels=2)
    path = save_residual_model(tmp_path / "r.pt", config.build(), config)
    assert "residual" in method_names()
    method = load_method("residual", checkpoint=path)
    assert isinstance(method, ResidualCompletion) and method.needs_geometry
    T, truth, face, rgb, raw = corridor_frame(cut_m=4.0)
    with pytest.raises(ConfigError, match="intrinsics and pose"):
        complete_many(method, [rgb], [raw])
    [(z, s)] = complete_many(method, [rgb], [raw], intrinsics=[INTR], poses=[T])
    assert z.shape == raw.shape


def test_hide_variants():
    rng = np.random.default_rng(1)
    depth = np.linspace(1.0, 5.0, 100, dtype=np.float32).reshape(10, 10)
    depth[0, :3] = 0.0
    cause = np.zeros((10, 10), np.uint8)
    cause[0, :2] = 1  # range holes of the sensor; [0, 2] is another hole
    own, region = hide_variant(depth, cause, "own", rng)
    assert np.array_equal(own, depth)
    assert region[0, :2].tolist() == [REGION_RANGE] * 2 and region[0, 2] == REGION_OTHER
    assert (region[depth > 0] == REGION_MEASURED).all()
    cut, region = hide_variant(depth, cause, "range", rng)
    hidden = (depth > 0) & (cut == 0)
    assert hidden.any() and (region[hidden] == REGION_RANGE).all()
    # everything hidden lies beyond everything kept
    assert depth[hidden].min() > cut[cut > 0].max()
    donor = depth.copy()
    donor[5:7, 5:7] = 0.0
    moved, region = hide_variant(depth, cause, "transplant", rng, donor)
    assert (moved[5:7, 5:7] == 0).all() and (region[5:7, 5:7] == REGION_OTHER).all()
    assert np.array_equal(moved[depth > 0][(donor > 0)[depth > 0]], depth[(depth > 0) & (donor > 0)])


def test_log_depth_nll_values():
    r = torch.tensor([[[[0.0, 0.5]]]])
    b = torch.tensor([[[[0.5, 0.25]]]])
    log_geo = torch.zeros_like(r)
    log_gt = torch.tensor([[[[0.2, 0.0]]]])
    mask = torch.tensor([[[[True, True]]]])
    laplace = log_depth_nll(r, b, log_geo, log_gt, mask, "laplace")
    assert laplace.item() == pytest.approx(((0.2 / 0.5 + math.log(0.5)) + (0.5 / 0.25 + math.log(0.25))) / 2)
    gauss = log_depth_nll(r, b, log_geo, log_gt, mask, "gaussian")
    assert gauss.item() == pytest.approx(((0.5 * 0.04 / 0.25 + math.log(0.5)) + (0.5 * 0.25 / 0.0625 + math.log(0.25))) / 2, abs=1e-6)
    # only masked pixels count
    assert log_depth_nll(r, b, log_geo, log_gt, torch.tensor([[[[True, False]]]])).item() == pytest.approx(
        0.2 / 0.5 + math.log(0.5))


def test_config_checks_and_yaml(tmp_path):
    with pytest.raises(ConfigError, match="variants"):
        ResidualTrainConfig(variants=["blur"])
    with pytest.raises(ConfigError, match="crop"):
        ResidualTrainConfig(crop=(100, 160))
    with pytest.raises(ValueError, match="likelihood"):
        ResidualModelConfig(likelihood="cauchy")
    (tmp_path / "c.yaml").write_text("steps: 7\nmodel: {width: 6, likelihood: gaussian}\n")
    c = load_residual_train_config(tmp_path / "c.yaml")
    assert c.steps == 7 and c.model == ResidualModelConfig(width=6, likelihood="gaussian")
    shipped_path = Path(__file__).resolve().parents[2] / "pdcmap" / "configs" / "residual.yaml"
    shipped = load_residual_train_config(shipped_path)
    assert shipped.model == load_residual_model()[1]  # the shipped model's architecture
    # the plane-prior ablation differs from the shipped recipe in its geometry and folder only
    ablation = load_residual_train_config(shipped_path.parent / "residual_no_plane_priors.yaml")
    assert ablation.geometry.prior_weight == 0 and shipped.geometry.prior_weight > 0
    assert ablation.out_dir != shipped.out_dir
    assert ResidualTrainConfig(**{**ablation.__dict__, "geometry": shipped.geometry,
                                  "out_dir": shipped.out_dir}) == shipped
    (tmp_path / "bad.yaml").write_text("stepz: 7\n")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_residual_train_config(tmp_path / "bad.yaml")


def test_training_learns_and_resumes(tmp_path, holey_layout):
    cfg = ResidualTrainConfig(train=[str(holey_layout)], val=[str(holey_layout)], out_dir=str(tmp_path / "run"),
                              frames_per_sequence=4, variants=["own"], steps=60, batch_size=2, crop=(32, 48),
                              lr=3e-3, workers=1, threads=0, save_every=20, progress=False,
                              model=ResidualModelConfig(width=4, levels=2, image_width=64))
    model = train_residual(cfg)
    net, config, meta = load_residual_model(model)
    val = meta["validation"]
    # the holes here are round holes on a smooth wall and a band at a box's edge: after 60
    # steps the network beats the geometry it corrects on them
    assert val["other_rmse"] < val["other_rmse_geometry"]
    assert len(list((tmp_path / "run" / "samples" / "train").glob("*.npz"))) == 4
    # resuming a finished run trains no further step and gives the same model
    again = train_residual(cfg, resume=True)
    net2, _, _ = load_residual_model(again)
    for a, b in zip(net.state_dict().values(), net2.state_dict().values()):
        assert torch.equal(a, b)
    other = ResidualTrainConfig(**{**cfg.__dict__, "model": ResidualModelConfig(width=6, levels=2, image_width=64)})
    with pytest.raises(CheckpointError, match="another model configuration"):
        train_residual(other, resume=True)


def test_source_by_name_names_its_model(tmp_path):
    from pdcmap.completion.sources import completion_method

    config = ResidualModelConfig(width=4, levels=2)
    path = save_residual_model(tmp_path / "r.pt", config.build(), config)
    source = completion_method("residual", path)
    assert source.method == "residual" and source.description == f"residual:{path.resolve()}"
    with pytest.raises(CheckpointError, match="missing.pt"):
        completion_method("residual", tmp_path / "missing.pt")


def test_cause_model_mixes_its_two_corrections():
    config = ResidualModelConfig(width=4, levels=2, causes=True)
    net = config.build().eval()
    torch.manual_seed(1)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.1 * torch.randn_like(p))
        x = torch.randn(1, RESIDUAL_CHANNELS, 16, 16)
        parts = net.components(x)
        r, b = net(x)
    p = torch.sigmoid(parts["range_logit"])
    r1, r2 = parts["r"][:, 0:1], parts["r"][:, 1:2]
    s1, s2 = math.sqrt(2) * parts["b"][:, 0:1], math.sqrt(2) * parts["b"][:, 1:2]
    torch.testing.assert_close(r, p * r1 + (1 - p) * r2)
    var = p * s1**2 + (1 - p) * s2**2 + p * (1 - p) * (r1 - r2) ** 2
    torch.testing.assert_close(math.sqrt(2) * b, torch.sqrt(var))
    # the mixture is at least as wide as the narrower cause
    assert torch.all(b >= torch.minimum(parts["b"][:, 0:1], parts["b"][:, 1:2]) - 1e-6)


def test_cause_model_trains_on_range_and_other_holes(tmp_path, holey_layout):
    cfg = ResidualTrainConfig(train=[str(holey_layout)], val=[str(holey_layout)], out_dir=str(tmp_path / "run"),
                              frames_per_sequence=4, variants=["own", "range"], steps=30, batch_size=2,
                              crop=(32, 48), lr=3e-3, workers=1, save_every=30, progress=False,
                              model=ResidualModelConfig(width=4, levels=2, image_width=64, causes=True))
    net, config, meta = load_residual_model(train_residual(cfg))
    assert config.causes and net.causes
    assert {"range_rmse", "other_rmse"} <= set(meta["validation"])


def test_shipped_model_loads_by_name_and_completes_a_room():
    method = load_method("residual")
    assert method.config.width == 8 and not method.config.causes
    T, truth, face, rgb, raw = corridor_frame(cut_m=4.0)
    [(z, sigma)] = complete_many(method, [rgb], [raw], intrinsics=[INTR], poses=[T])
    hole = raw == 0
    assert np.array_equal(z[~hole], raw[~hole].astype(np.float32))
    assert np.isfinite(z).all() and (z[hole] > 0).all() and (sigma[hole] > 0).all()
    # the far end of the corridor (beyond the 4 m cut, at most 9 m away) is completed
    # beyond the cut, within the network's bound of e^2 around the geometry
    assert np.median(z[hole]) > 4.0 and z[hole].max() < 9.0 * math.exp(2.0)


def test_rim_depth_is_the_deepest_measurement_around_each_hole():
    from pdcmap.completion.residual import rim_depth

    depth = np.full((6, 8), 2.0, np.float32)
    depth[1:3, 1:3] = 0.0  # a hole ringed by 2 m, one rim pixel at 3 m
    depth[0, 1] = 3.0
    depth[4:, 5:] = 0.0  # a hole in the corner, one rim pixel at 5 m
    depth[3, 6] = 5.0
    ring = rim_depth(depth)
    assert (ring[1:3, 1:3] == 3.0).all() and (ring[4:, 5:] == 5.0).all()
    assert (ring[depth > 0] == 0).all()
    x = residual_features(np.zeros((6, 8, 3), np.uint8), depth, np.where(depth > 0, depth, 4.0), np.ones_like(depth),
                          np.where(depth > 0, MEASURED, FACING_WALL).astype(np.int8), rim=True)
    assert x.shape[0] == RESIDUAL_CHANNELS + 1
    far = np.percentile(depth[depth > 0], 99)
    np.testing.assert_allclose(x[17][1:3, 1:3], np.log(3.0 / far), rtol=1e-5)
    assert (x[17][depth > 0] == 0).all()


def test_geometry_settings_travel_with_the_model(tmp_path, holey_layout):
    """A model trained on the geometry without plane priors runs that geometry, and its
    samples are not mixed with samples of the default geometry."""
    from pdcmap.completion.geometric import GeometryConfig
    from pdcmap.completion.train_residual import prepare_samples
    from pdcmap.data.open import open_sequence

    cfg = ResidualTrainConfig(train=[str(holey_layout)], val=[], out_dir=str(tmp_path / "run"),
                              frames_per_sequence=2, variants=["own"], steps=2, batch_size=2, crop=(32, 48),
                              workers=1, save_every=2, progress=False,
                              model=ResidualModelConfig(width=4, levels=2, image_width=64),
                              geometry=GeometryConfig(prior_weight=0.0))
    model = train_residual(cfg)
    method = ResidualCompletion.from_checkpoint(model)
    assert method.geometry.config.prior_weight == 0.0
    assert method.geometry.config.up == GeometryConfig().up  # the rest stays at its defaults
    # the samples are those of the geometry without priors
    frame = open_sequence(holey_layout)[0]
    sample = np.load(next((tmp_path / "run" / "samples" / "train").glob("*00000_own.npz")))
    expected = GeometryCompletion(GeometryConfig(prior_weight=0.0)).complete_detailed(
        frame.rgb, np.asarray(frame.depth, np.float32), frame.intrinsics, frame.T_WC)
    np.testing.assert_allclose(sample["geo"], expected.depth)
    # the same folder refuses samples of another geometry instead of mixing them in
    with pytest.raises(ConfigError, match="another geometry configuration.*prior_weight"):
        prepare_samples([holey_layout], tmp_path / "run" / "samples" / "train", 2, ["own"], workers=1,
                        progress=False)
    # a model without the record (as the shipped one may be) runs the default geometry
    plain = ResidualModelConfig(width=4, levels=2)
    path = save_residual_model(tmp_path / "plain.pt", plain.build(), plain)
    assert ResidualCompletion.from_checkpoint(path).geometry.config == GeometryConfig()
