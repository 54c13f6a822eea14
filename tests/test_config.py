from dataclasses import dataclass, field

import pytest

from pdcmap.config import from_dict, load_yaml, save_yaml
from pdcmap.errors import ConfigError


@dataclass
class Inner:
    k: float = 0.5
    name: str = "a"


@dataclass
class Outer:
    n: int = 3
    inner: Inner = field(default_factory=Inner)
    sizes: tuple[int, ...] = (1, 2)


def test_from_dict_nested_and_defaults():
    cfg = from_dict(Outer, {"n": 4, "inner": {"k": 2}})
    assert cfg.n == 4 and cfg.inner.k == 2.0 and isinstance(cfg.inner.k, float)
    assert cfg.inner.name == "a" and cfg.sizes == (1, 2)


def test_unknown_key_is_rejected():
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(Outer, {"inner": {"kk": 1}})


def test_wrong_type_is_rejected():
    with pytest.raises(ConfigError, match="expected int"):
        from_dict(Outer, {"n": "three"})


def test_yaml_round_trip(tmp_path):
    cfg = Outer(n=7, inner=Inner(k=0.25, name="b"), sizes=(3,))
    save_yaml(cfg, tmp_path / "c.yaml")
    assert load_yaml(Outer, tmp_path / "c.yaml") == cfg


def test_missing_and_invalid_yaml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_yaml(Outer, tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("n: [1,\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_yaml(Outer, bad)
