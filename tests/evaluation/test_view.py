"""The rerun view logs a recording (.rrd) without a viewer."""

from __future__ import annotations

import pytest

from pdcmap.errors import ConfigError

from _eval_scene import OracleCompletion, map_config, room_sequence

rr = pytest.importorskip("rerun")


def test_view_writes_an_rrd_with_every_stream(tmp_path):
    from pdcmap.evaluation.view import view_sequence

    seq, cfg = room_sequence(4), map_config()
    path = tmp_path / "run.rrd"
    m = view_sequence(seq, cfg, strategy="RC", completion=OracleCompletion(sigma=0.05), save=path,
                      map_every=2, progress=False)
    assert m.frames_integrated == 4
    assert path.is_file() and path.stat().st_size > 10_000
    data = path.read_bytes()
    for entity in (b"world/camera", b"images/rgb", b"images/depth_raw", b"images/depth_completed",
                   b"images/sigma", b"world/map/occupied", b"images/free_space_slice"):
        assert entity in data, entity


def test_view_without_completion_for_R(tmp_path):
    from pdcmap.evaluation.view import view_sequence

    seq, cfg = room_sequence(2), map_config()
    view_sequence(seq, cfg, strategy="R", save=tmp_path / "r.rrd", progress=False)
    assert b"images/depth_completed" not in (tmp_path / "r.rrd").read_bytes()


def test_missing_rerun_is_a_clear_error(monkeypatch):
    import builtins

    from pdcmap.evaluation import view

    real_import = builtins.__import__

    def no_rerun(name, *a, **k):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rerun)
    with pytest.raises(ConfigError, match=r"pdcmap\[view\]"):
        view.import_rerun()
