"""Fusion rules by name (``FusionConfig.rule``): paper, margin (default), bounded, on
hand-made frames integrated through the library's own per-frame path."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from pdcmap.cli._mapping_args import add_fusion_options, fusion_config_from_args
from pdcmap.config import from_dict, load_yaml
from pdcmap.errors import ConfigError
from pdcmap.evaluation.frame_fusion import integrate_fused
from pdcmap.evaluation.fusion import FUSION_RULES, FusionConfig, fuse, map_config_for_fusion
from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping.config import interiornet

L_MIN = -5.015
H, W = 48, 64
INTR = (40.0, 40.0, 31.5, 23.5)


def _frame(rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw depth of a wall at 4 m (sensor noise, fresh each view) with a hole in the
    left half, and a completion that fills the hole 0.5 m too far with a large sigma
    (free space only), the same in every view: a correlated overshoot."""
    raw = (4.0 + rng.normal(0, 0.005, (H, W))).astype(np.float32)
    raw[:, : W // 2] = 0.0
    completed = np.full((H, W), 4.5, np.float32)
    sigma = np.full((H, W), 0.3, np.float32)
    return raw, completed, sigma


def _run(fusion: FusionConfig, views: int = 8) -> OccupancyMap:
    config = map_config_for_fusion(MapConfig(voxel_size=0.05, map_size=5.12, origin=(-2.56, -2.56, -0.5)), fusion)
    m = OccupancyMap(config)
    rng = np.random.default_rng(0)
    for _ in range(views):
        raw, completed, sigma = _frame(rng)
        fused = fuse("RC", raw, completed, sigma, sensor=config.sensor, config=fusion)
        assert fused.free_only[:, : W // 2].all() and not fused.free_only[:, W // 2:].any()
        integrate_fused(m, fused, np.eye(4), INTR, fusion)
    return m


def _points(side: float, z) -> np.ndarray:
    z = np.asarray(z, np.float64)
    return np.stack([side * 0.3 * z, np.full_like(z, 0.025), z], axis=1)


def test_bounded_rule_stops_repeated_overshoots_at_the_cap_and_lets_the_sensor_add_up():
    z = np.arange(0.5, 3.0, 0.1)
    bounded = _run(FusionConfig(rule="bounded", free_only_cap=3, free_only_margin_sigmas=0.0))
    paper = _run(FusionConfig(rule="paper"))
    hole, measured = _points(-1.0, z), _points(1.0, z)
    np.testing.assert_allclose(bounded.log_odds(hole), 3 * L_MIN, rtol=1e-5)
    np.testing.assert_allclose(paper.log_odds(hole), 8 * L_MIN, rtol=1e-5)
    np.testing.assert_allclose(bounded.log_odds(measured), 8 * L_MIN, rtol=1e-5)
    # Behind the true wall (4 m) the overshoot carves less: the paper's sum makes the
    # band 4.0-4.2 m more free than one view of the completion can.
    behind = _points(-1.0, [4.1])
    assert paper.log_odds(behind)[0] < bounded.log_odds(behind)[0] < 0


def test_rules_by_name_set_margin_and_cap():
    assert FusionConfig().rule == "bounded" and FusionConfig().margin_sigmas == 1.0
    assert FusionConfig().map_free_only_cap == 6 and FusionConfig(rule="margin").map_free_only_cap == 0
    assert FusionConfig(rule="paper", free_only_margin_sigmas=2.0).margin_sigmas == 0.0
    b = FusionConfig(rule="bounded", free_only_cap=4, free_only_margin_sigmas=0.5)
    assert (b.margin_sigmas, b.map_free_only_cap) == (0.5, 4)
    assert set(FUSION_RULES) == {"paper", "margin", "bounded"}
    with pytest.raises(ConfigError, match="unknown fusion rule"):
        FusionConfig(rule="max")
    with pytest.raises(ConfigError, match="free_only_cap"):
        FusionConfig(rule="bounded", free_only_cap=0)
    # paper = margin with no margin, frame for frame.
    rng = np.random.default_rng(1)
    raw, completed, sigma = _frame(rng)
    a = fuse("RC", raw, completed, sigma, sensor=interiornet(), config=FusionConfig(rule="paper"))
    c = fuse("RC", raw, completed, sigma, sensor=interiornet(),
             config=FusionConfig(rule="margin", free_only_margin_sigmas=0.0))
    np.testing.assert_array_equal(a.depth, c.depth)
    np.testing.assert_array_equal(a.sigma, c.sigma)


def test_a_map_without_the_rules_cap_is_refused():
    fusion = FusionConfig(rule="bounded", free_only_cap=4)
    m = OccupancyMap(MapConfig(voxel_size=0.05, map_size=5.12))
    raw, completed, sigma = _frame(np.random.default_rng(2))
    fused = fuse("RC", raw, completed, sigma, sensor=m.config.sensor, config=fusion)
    with pytest.raises(ConfigError, match="free_only_cap 4"):
        integrate_fused(m, fused, np.eye(4), INTR, fusion)
    assert map_config_for_fusion(m.config, fusion).sensor.free_only_cap == 4
    assert map_config_for_fusion(m.config, FusionConfig(rule="margin")) is m.config
    # Strategies without free-space-only pixels get no cap under any rule.
    for strategy in ("R", "RC-quadratic", "RC-maxdepth", "GT"):
        assert map_config_for_fusion(m.config, fusion, strategy) is m.config
    assert map_config_for_fusion(m.config, fusion, "C").sensor.free_only_cap == 4
    # A map without the cap takes frames without free-space-only pixels under any rule.
    integrate_fused(m, fuse("R", raw, sensor=m.config.sensor, config=fusion), np.eye(4), INTR, fusion)


def test_the_rule_comes_from_the_command_line_and_from_yaml(tmp_path):
    parser = argparse.ArgumentParser()
    add_fusion_options(parser)
    args = parser.parse_args(["--fusion-rule", "bounded", "--free-only-cap", "8", "--free-only-margin", "0"])
    f = fusion_config_from_args(args)
    assert (f.rule, f.free_only_cap, f.margin_sigmas) == ("bounded", 8, 0.0)
    assert fusion_config_from_args(parser.parse_args([])).rule == "bounded"
    with pytest.raises(SystemExit):
        parser.parse_args(["--fusion-rule", "sum"])
    path = tmp_path / "fusion.yaml"
    path.write_text("rule: bounded\nfree_only_cap: 5\nfree_only_margin_sigmas: 0.5\n")
    assert load_yaml(FusionConfig, path) == FusionConfig(rule="bounded", free_only_cap=5, free_only_margin_sigmas=0.5)
    assert from_dict(FusionConfig, {"rule": "paper"}).margin_sigmas == 0.0
