"""pdcmap's numba cache is keyed on all of its compiled source (pdcmap._numba): numba
alone checks only a function's own file, so a change to a function it calls in another
file would leave a stale compiled copy in use."""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import pytest

import pdcmap
from pdcmap import _numba

ROOT = Path(pdcmap.__file__).resolve().parent


def _numba_modules():
    for info in pkgutil.walk_packages([str(ROOT)], prefix="pdcmap."):
        path = ROOT.joinpath(*info.name.split(".")[1:])
        path = path / "__init__.py" if info.ispkg else path.with_suffix(".py")
        if "cache=True" in path.read_text() and info.name != "pdcmap._numba":
            yield info.name, path


def test_every_cached_kernel_compiles_through_pdcmaps_njit():
    """Imported from numba directly, a kernel would fall back to numba's own cache."""
    modules = list(_numba_modules())
    assert len(modules) >= 10
    helper = Path(__file__).parent / "mapping" / "octree_helpers.py"
    for name, path in [*modules, ("octree_helpers", helper)]:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "numba":
                assert not {a.name for a in node.names} & {"njit", "jit"}, f"{name} imports njit from numba"
            if isinstance(node, ast.Attribute) and node.attr in ("njit", "jit"):
                assert not (isinstance(node.value, ast.Name) and node.value.id == "numba"), f"{name} uses numba.{node.attr}"


@pytest.mark.skipif(not _numba.LOCATOR_INSTALLED, reason="this numba lacks the cache locator interface")
def test_cached_kernels_keep_their_cache_under_the_source_hash():
    n = 0
    for name, path in _numba_modules():
        module = importlib.import_module(name)
        for obj in vars(module).values():
            cache = getattr(obj, "_cache", None)
            if getattr(obj, "__module__", None) != name or cache is None or not hasattr(cache, "_cache_path"):
                continue
            assert cache._cache_path == _numba.cache_dir_for(str(path)), obj
            assert cache._cache_path.endswith("numba-" + _numba.source_hash())
            n += 1
    assert n > 50


def test_the_hash_follows_every_numba_source_file(tmp_path):
    (tmp_path / "sub").mkdir()
    kernel = tmp_path / "sub" / "kernel.py"
    kernel.write_text("from pdcmap._numba import njit  # numba\n")
    plain = tmp_path / "plain.py"
    plain.write_text("x = 1\n")
    first = _numba.source_hash.__wrapped__(tmp_path)
    plain.write_text("x = 2\n")  # no numba in it: not part of the hash
    assert _numba.source_hash.__wrapped__(tmp_path) == first
    kernel.write_text("from pdcmap._numba import njit  # numba, changed\n")
    assert _numba.source_hash.__wrapped__(tmp_path) != first


def test_njit_keeps_numbas_behaviour():
    @_numba.njit(cache=False)
    def add(a, b):
        return a + b

    @_numba.njit
    def twice(a):
        return 2 * a

    assert add(2, 3) == 5 and twice(4) == 8


def test_only_caches_of_other_hashes_left_for_a_day_are_removed(tmp_path):
    import os
    import time

    own = tmp_path / ("numba-" + "a" * 16)
    recent, old = tmp_path / ("numba-" + "b" * 16), tmp_path / ("numba-" + "c" * 16)
    other = tmp_path / "unrelated"
    for d in (own, recent, old, other):
        d.mkdir()
    day_ago = time.time() - _numba.STALE_AFTER_S - 60
    os.utime(old, (day_ago, day_ago))
    os.utime(other, (day_ago, day_ago))
    _numba._remove_other_versions(str(own))
    assert own.is_dir() and recent.is_dir() and other.is_dir() and not old.exists()
