"""Saving and loading maps: exact round trip, clear errors, atomic writes."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from fake_maps import DenseFakeMap, sphere_map
from pdcmap.errors import MapFileError
from pdcmap.mapping import io as map_io
from pdcmap.mapping.io import FORMAT_VERSION, MAGIC, load_state, read_header
from pdcmap.mapping import MapConfig, OccupancyMap, occupancy_map
from pdcmap.mapping.occupancy_map import load_map, save_map


class StateMap:
    """A map whose state is an arbitrary dict (exercises every storable type)."""

    def __init__(self, state, config=None):
        self.state = state
        self.config = config

    def state_dict(self):
        return self.state

    @classmethod
    def from_state_dict(cls, state):
        return cls(state)


def _rich_state():
    rng = np.random.default_rng(0)
    return {
        "L": rng.normal(size=(5, 8, 8, 8)).astype(np.float32),
        "W": rng.integers(0, 20, size=(5, 8, 8, 8)).astype(np.float32),
        "coords": rng.integers(-1000, 1000, size=(5, 3)).astype(np.int64),
        "scale": np.array([0, 1, 2, 3, 0], np.int8),
        "observed": rng.random((7, 3)) > 0.5,
        "big_endian": np.arange(6, dtype=">u4").reshape(2, 3),
        "fortran": np.asfortranarray(rng.normal(size=(3, 4))),
        "empty": np.zeros((0, 3), np.int32),
        "nan": np.array([np.nan, np.inf, -0.0], np.float64),
        "n_blocks": np.int64(5),
        "voxel_size": np.float32(0.0146),
        "flag": np.bool_(True),
        "frames": 31,
        "map_size": 15.0,
        "name": "room",
        "origin": (-7.5, -7.5, -7.5),
        "nothing": None,
        "sensor": {"k_sigma": 0.0016, "model": "quadratic", "range": [0.1, 8.0]},
    }


def _assert_same_state(a, b):
    assert set(a) == set(b)
    for key, value in a.items():
        other = b[key]
        assert type(other) is type(value), key
        if isinstance(value, (np.ndarray, np.generic)):
            assert other.dtype == value.dtype and np.shape(other) == np.shape(value), key
            assert np.asarray(other).tobytes() == np.ascontiguousarray(value).tobytes(), key
        else:
            assert other == value, key


def test_round_trip_is_exact(tmp_path):
    state = _rich_state()
    path = save_map(StateMap(state, config={"voxel_size": 0.0146}), tmp_path / "a" / "map.pdcmap")
    loaded = load_map(path, map_class=StateMap)
    _assert_same_state(state, loaded.state)
    header = read_header(path)
    assert header["version"] == FORMAT_VERSION and header["config"] == {"voxel_size": 0.0146}
    assert path.read_bytes().startswith(MAGIC)
    assert not list(path.parent.glob(".*.tmp"))


def test_round_trip_of_a_map_keeps_its_queries(tmp_path):
    m = sphere_map(n=16, voxel_size=0.1, radius=0.4, observed_margin=0.3)
    path = save_map(m, tmp_path / "sphere.pdcmap")
    loaded = load_map(path, map_class=DenseFakeMap)
    points = np.random.default_rng(1).uniform(-0.9, 0.9, size=(500, 3))
    np.testing.assert_array_equal(loaded.log_odds(points), m.log_odds(points))
    np.testing.assert_array_equal(loaded.observed(points), m.observed(points))
    assert read_header(path)["config"]["sensor"] == {"k_sigma": 0.0016, "preset": "interiornet"}
    # Saving the loaded map gives the same bytes: the format is deterministic.
    again = save_map(loaded, tmp_path / "again.pdcmap")
    assert again.read_bytes() == path.read_bytes()


@pytest.fixture
def saved(tmp_path):
    return save_map(StateMap(_rich_state()), tmp_path / "map.pdcmap")


@pytest.mark.parametrize("keep", [0, 5, 12, 19, 60, "half", -33, -1])
def test_truncated_file_is_rejected(saved, keep):
    data = saved.read_bytes()
    keep = len(data) // 2 if keep == "half" else keep
    saved.write_bytes(data[:keep])
    with pytest.raises(MapFileError, match=r"(truncated|empty)") as info:
        load_state(saved)
    assert str(saved) in str(info.value)


@pytest.mark.parametrize("where", ["header", "payload", "digest"])
def test_flipped_byte_is_rejected(saved, where):
    data = bytearray(saved.read_bytes())
    header_len = struct.unpack_from("<Q", data, 12)[0]
    position = {"header": 20 + header_len // 2, "payload": 20 + header_len + 100, "digest": len(data) - 3}[where]
    data[position] ^= 0x10
    saved.write_bytes(bytes(data))
    with pytest.raises(MapFileError, match="corrupt") as info:
        load_state(saved)
    assert str(saved) in str(info.value)


def test_wrong_version_and_magic_are_rejected(saved, tmp_path):
    data = bytearray(saved.read_bytes())
    struct.pack_into("<I", data, 8, 99)
    saved.write_bytes(bytes(data))
    with pytest.raises(MapFileError, match=r"version 99.*version 1"):
        load_state(saved)
    other = tmp_path / "image.png"
    other.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    with pytest.raises(MapFileError, match="magic") as info:
        load_map(other, map_class=StateMap)
    assert "image.png" in str(info.value)
    with pytest.raises(MapFileError, match="not found"):
        load_map(tmp_path / "missing.pdcmap", map_class=StateMap)
    with pytest.raises(MapFileError, match="folder"):
        load_map(tmp_path, map_class=StateMap)


def test_failed_write_keeps_the_old_file(saved, monkeypatch):
    before = saved.read_bytes()
    calls = []

    def failing(array):
        calls.append(1)
        if len(calls) == 3:
            raise OSError("disk full")
        return original(array)

    original = map_io._array_bytes
    monkeypatch.setattr(map_io, "_array_bytes", failing)
    with pytest.raises(OSError, match="disk full"):
        save_map(StateMap({"a": np.ones(10), "b": np.ones(1000), "c": np.zeros(5)}), saved)
    assert saved.read_bytes() == before
    assert not list(saved.parent.glob(".*.tmp"))
    load_state(saved)


def test_unstorable_state_is_rejected_before_writing(tmp_path):
    target = tmp_path / "bad.pdcmap"
    with pytest.raises(MapFileError, match="dtype"):
        save_map(StateMap({"objects": np.array([object()], dtype=object)}), target)
    with pytest.raises(MapFileError, match="cannot be stored"):
        save_map(StateMap({"fn": len}), target)
    assert not target.exists()


def test_inconsistent_state_names_the_file(saved):
    class Strict:
        @classmethod
        def from_state_dict(cls, state):
            raise KeyError("blocks")

    with pytest.raises(MapFileError, match="inconsistent") as info:
        load_map(saved, map_class=Strict)
    assert str(saved) in str(info.value)


def _multiscale_map():
    """A real map whose blocks sit at several scales (near wall and far floor)."""
    m = OccupancyMap(MapConfig(voxel_size=0.05, map_size=12.8))
    v, u = np.mgrid[0:48, 0:64]
    depth = (1.0 + 6.0 * v / 47.0).astype(np.float32)  # a ramp from 1 m to 7 m
    for shift in (0.0, 0.3):
        T = np.eye(4)
        T[0, 3] = shift
        m.integrate(depth, T, (55.0, 55.0, 31.5, 23.5))
    return m


def test_saving_in_bands_writes_the_same_bytes(tmp_path, monkeypatch):
    m = _multiscale_map()
    scales = set(np.unique(m.state_dict()["tree.block_i"][:, 5]).tolist())
    assert len(scales) >= 2, scales  # coarse blocks: their unused cells are zeroed per band
    whole = map_io.save_state(m.state_dict(), tmp_path / "whole.pdcmap", "OccupancyMap", m.config)
    monkeypatch.setattr(occupancy_map, "SAVE_BAND_BLOCKS", 7)  # many bands, the last one short
    banded = save_map(m, tmp_path / "banded.pdcmap")
    assert banded.read_bytes() == whole.read_bytes()
    back = load_map(banded)
    assert back.free_volume() == m.free_volume() and back.occupied_volume() == m.occupied_volume()


def test_bands_that_do_not_make_up_the_array_are_rejected(saved):
    before = saved.read_bytes()
    short = map_io.RowChunks(np.float32, (10, 4), lambda: (np.zeros((4, 4), np.float32) for _ in range(2)))
    with pytest.raises(MapFileError, match="'cells'.*8 rows, expected 10") as info:
        save_map(StateMap({"a": np.ones(3), "cells": short}), saved)
    assert str(saved) in str(info.value)
    wrong = map_io.RowChunks(np.float32, (4, 4), lambda: [np.zeros((4, 3), np.float32)])
    with pytest.raises(MapFileError, match="does not fit"):
        save_map(StateMap({"cells": wrong}), saved)
    assert saved.read_bytes() == before
    assert not list(saved.parent.glob(".*.tmp"))
