"""Exceptions raised by pdcmap for bad input.

Every error names the file (where there is one) and the problem, so that a user never
has to read a traceback from deep inside numpy to learn what is wrong.
"""

from __future__ import annotations

from pathlib import Path


class PdcmapError(Exception):
    """Base class of all errors pdcmap raises on purpose."""


class DataError(PdcmapError, ValueError):
    """A data file or sequence is missing, corrupt or inconsistent.

    Parameters
    ----------
    path : str or Path or None
        The offending file or folder.
    problem : str
        What is wrong, in words a user can act on.
    """

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path is not None else problem)


class MapFileError(DataError):
    """A saved occupancy map is truncated, corrupt or of an unknown version."""


class CheckpointError(DataError):
    """A model checkpoint is truncated, corrupt or of another architecture."""


class ConfigError(PdcmapError, ValueError):
    """A configuration file or value is invalid."""


class ConfigWarning(UserWarning):
    """A setting is valid but most likely not what was meant (a map cube much larger
    than asked for, a map left empty by its voxel size)."""
