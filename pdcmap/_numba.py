"""pdcmap's ``njit``: numba's, with an on-disk cache keyed on all of pdcmap's compiled source.

Numba's cache (``cache=True``) checks only the source file of the function it loads, not
the files of the functions it calls or inlines (numba issue #1833, and its
documentation's caching notes). So after an update that changes, say,
``mapping/octree.py`` alone, the cached integrator in ``mapping/integrator.py`` keeps
running the old octree code: silently wrong maps, or writes past the end of a row when a
layout changed. Functions compiled through :func:`njit` here keep their cache in
``__pycache__/numba-<hash>`` beside their file, the hash being that of every pdcmap
source file that uses numba; any change to one of them gives every function a fresh
cache, and the directories of other hashes are removed once a day has passed without
their being written to.

Every module of pdcmap (and every test helper) that compiles with ``cache=True`` imports
``njit`` from here, before it defines a function (``tests/test_numba_cache.py`` checks it).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from functools import lru_cache
from pathlib import Path

import numba
from numba import prange  # noqa: F401  (re-exported: modules take both from here)

PACKAGE_DIR = Path(__file__).resolve().parent
CACHE_PREFIX = "numba-"
#: Marks a Python function compiled through :func:`njit` (read by the locator).
_MARK = "_pdcmap_source_keyed_cache"


@lru_cache(maxsize=4)
def source_hash(package_dir: Path = PACKAGE_DIR) -> str:
    """SHA-256 (16 hex digits) of every source file under ``package_dir`` that mentions
    numba (their paths and contents)."""
    h = hashlib.sha256()
    for path in sorted(Path(package_dir).rglob("*.py")):
        text = path.read_bytes()
        if b"numba" in text:
            h.update(path.relative_to(package_dir).as_posix().encode() + b"\0" + text)
    return h.hexdigest()[:16]


def cache_dir_for(py_file: str) -> str:
    """Where functions of ``py_file`` keep their cache."""
    return os.path.join(os.path.dirname(os.path.abspath(py_file)), "__pycache__", CACHE_PREFIX + source_hash())


#: Caches of other source hashes untouched this long (s) are removed. Not at once: a
#: process started from the older source may still be loading and writing its own.
STALE_AFTER_S = 24 * 3600.0


def _remove_other_versions(cache_dir: str) -> None:
    """Drop the sibling cache directories of other source hashes not written to for
    :data:`STALE_AFTER_S` (best effort)."""
    parent, own = os.path.split(cache_dir)
    try:
        names = os.listdir(parent)
    except OSError:
        return
    now = time.time()
    for name in names:
        path = os.path.join(parent, name)
        if name.startswith(CACHE_PREFIX) and name != own:
            try:
                stale = now - os.stat(path).st_mtime > STALE_AFTER_S
            except OSError:
                continue
            if stale:
                shutil.rmtree(path, ignore_errors=True)


def _install_locator() -> bool:
    """Put the source-keyed locator first in numba's list (for marked functions only).

    Returns False, leaving numba's default cache, if this numba lacks the (private)
    locator interface.
    """
    try:
        from numba.core import caching
        base_mixin, base, impl = caching._SourceFileBackedLocatorMixin, caching._CacheLocator, caching.CacheImpl
        locators = impl._locator_classes
    except (ImportError, AttributeError):
        return False

    class SourceKeyedLocator(base_mixin, base):
        """Caches of pdcmap functions under ``__pycache__/numba-<source hash>``."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = cache_dir_for(py_file)

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            if not getattr(py_func, _MARK, False):
                return None
            fresh = not os.path.isdir(cache_dir_for(py_file))
            self = super().from_function(py_func, py_file)
            if self is not None and fresh:
                _remove_other_versions(self._cache_path)
            return self

    if not any(getattr(c, "__name__", "") == SourceKeyedLocator.__name__ for c in locators):
        locators.insert(0, SourceKeyedLocator)
    return True


LOCATOR_INSTALLED = _install_locator()


def njit(*args, **kwargs):
    """``numba.njit`` (same arguments), its cache keyed on pdcmap's source (see above)."""
    if len(args) == 1 and callable(args[0]) and not kwargs:
        setattr(args[0], _MARK, True)
        return numba.njit(args[0])

    def decorate(func):
        setattr(func, _MARK, True)
        return numba.njit(*args, **kwargs)(func)

    return decorate
