"""Command-line options and argument types shared by several ``pdcmap`` commands.

Numbers: :func:`integer` and :func:`real` build the argparse ``type`` of every numeric
option, so that a value out of range (zero, negative, NaN, infinite or absurdly large)
is refused by the parser with one line naming the option, before any work starts.

Outputs: every command that writes declares its output folders and files with
:func:`declare_outputs`; :func:`pdcmap.cli.main` checks each one with
:func:`check_output` (not a file where a folder is wanted, not a folder where a file
is, creatable and writable) before the command runs, and :func:`guard_output` removes
the folders the command created if it fails and leaves them empty.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Callable, Iterator

from pdcmap.errors import DataError

#: The kinds of output :func:`declare_outputs` knows.
FOLDER, FILE = "folder", "file"

#: The most frames a command generates (a frame count beyond it is a typo, and would
#: only fail later allocating memory for the trajectory): 10^6 frames are 9 h at 30 Hz.
MAX_FRAMES = 1_000_000


# ----------------------------------------------------------------------------- numbers
def integer(at_least: int | None = None, at_most: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` reading a whole number in ``[at_least, at_most]`` (either
    end optional); anything else is refused with a message giving the range."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if at_least is not None and value < at_least:
            raise argparse.ArgumentTypeError(f"must be at least {at_least}, got {value}")
        if at_most is not None and value > at_most:
            raise argparse.ArgumentTypeError(f"must be at most {at_most:,}, got {value:,}")
        return value

    parse.__name__ = "integer"
    return parse


def real(at_least: float | None = None, above: float | None = None,
         at_most: float | None = None) -> Callable[[str], float]:
    """An argparse ``type`` reading a finite number, ``>= at_least`` or ``> above`` and
    ``<= at_most`` where given; NaN and infinity are always refused."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if at_least is not None and value < at_least:
            raise argparse.ArgumentTypeError(f"must be at least {at_least:g}, got {value:g}")
        if above is not None and value <= above:
            raise argparse.ArgumentTypeError(f"must be greater than {above:g}, got {value:g}")
        if at_most is not None and value > at_most:
            raise argparse.ArgumentTypeError(f"must be at most {at_most:g}, got {value:g}")
        return value

    parse.__name__ = "number"
    return parse


#: Counts that must be at least 1 (frames, batch sizes, strides, ...).
positive_int = integer(at_least=1)
#: Counts that may be 0 (scenes of a split, "every N frames" where 0 = never).
non_negative_int = integer(at_least=0)
#: Seeds (NumPy's generators take non-negative seeds only).
seed_int = integer(at_least=0)
#: Frame counts of generated sequences.
frame_count = integer(at_least=1, at_most=MAX_FRAMES)
#: Lengths and sizes in metres (voxels, cubes, depth ranges).
positive_real = real(above=0.0)
#: Factors and margins where 0 means "off".
non_negative_real = real(at_least=0.0)
#: Positions in metres (any finite value).
finite_real = real()


def frame_range(text: str) -> tuple[int, int | None]:
    """An argparse ``type`` reading frames as ``N`` (the first N), ``A:B`` (frames A to
    B - 1, 0-based) or ``A:`` (frame A to the end); returns ``(start, stop)``, ``stop``
    None for "to the end"."""
    head, sep, tail = text.partition(":")
    try:
        if not sep:
            start, stop = 0, int(head)
        else:
            start = int(head) if head.strip() else 0
            stop = int(tail) if tail.strip() else None
    except ValueError:
        raise argparse.ArgumentTypeError(f"frames must look like N, A:B or A:, got {text!r}") from None
    if start < 0 or (stop is not None and stop <= start):
        raise argparse.ArgumentTypeError(f"frames {text!r} hold no frame (need 0 <= A < B, or N >= 1)")
    return start, stop


def named_path(text: str) -> tuple[str, str]:
    """An argparse ``type`` reading ``NAME=PATH`` (a labelled input of a comparison);
    returns ``(NAME, PATH)``."""
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"expected NAME=PATH, got {text!r}")
    return name, path


def frames_view(sequence, frames: tuple[int, int | None] | None):
    """The view of ``sequence`` that a :func:`frame_range` value names (the sequence
    itself for None)."""
    if frames is None:
        return sequence
    return sequence.between(*frames)


def split_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``; ValueError unless two integers joined by ``x``."""
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def size_type(example: str, minimum: int, maximum: int = 16384) -> Callable[[str], tuple[int, int]]:
    """An argparse ``type`` reading an image size ``WxH`` (pixels, each side in
    ``[minimum, maximum]``)."""

    def size(text: str) -> tuple[int, int]:
        try:
            w, h = split_size(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"size must look like {example}, got {text!r}") from None
        if w < minimum or h < minimum:
            raise argparse.ArgumentTypeError(f"size must be at least {minimum}x{minimum}, got {text!r}")
        if w > maximum or h > maximum:
            raise argparse.ArgumentTypeError(f"size must be at most {maximum}x{maximum}, got {text!r}")
        return w, h

    return size


# ----------------------------------------------------------------------------- outputs
def declare_outputs(parser: argparse.ArgumentParser, **outputs: tuple[str, str]) -> None:
    """Declare the outputs a command writes: ``dest=(option, kind)`` with ``kind``
    :data:`FOLDER` or :data:`FILE`, e.g. ``declare_outputs(p, out=("--out", FOLDER))``.

    :func:`pdcmap.cli.main` checks and guards them (:func:`guarded_outputs`).
    """
    for option, kind in outputs.values():
        if kind not in (FOLDER, FILE):
            raise ValueError(f"{option}: unknown output kind {kind!r}")
    parser.set_defaults(outputs=dict(outputs))


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (``path`` made absolute)."""
    path = Path(os.path.abspath(path))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_output(path: str | Path, option: str, kind: str = FOLDER) -> Path:
    """Check that the output ``path`` of option ``option`` can be written, before any
    work starts.

    A folder (``kind`` :data:`FOLDER`) must not be an existing file; a file
    (:data:`FILE`) must not be an existing folder. The folder (or the file's folder)
    must exist and be writable, or be creatable: its nearest existing ancestor a
    folder we may write into.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    DataError
        Naming the path, the option and the problem.
    """
    path = Path(path)
    if kind == FOLDER and path.exists() and not path.is_dir():
        raise DataError(path, f"{option} must be a folder, but a file of that name exists")
    if kind == FILE and path.is_dir():
        raise DataError(path, f"{option} must be a file name, but this is a folder")
    folder = path if kind == FOLDER else path.parent
    existing = _nearest_existing(folder)
    if not existing.is_dir():
        raise DataError(path, f"cannot create {option}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        what = "write into" if existing == Path(os.path.abspath(folder)) else "create folders in"
        raise DataError(path, f"permission denied: cannot {what} {existing} ({option})")
    return path


@contextmanager
def guard_output(path: str | Path, option: str, kind: str = FOLDER) -> Iterator[Path]:
    """:func:`check_output`, then run the block; if it raises, remove the folders it
    created for ``path`` that it left empty (deepest first), so that a command failing
    on bad input leaves nothing behind."""
    path = check_output(path, option, kind)
    folder = Path(os.path.abspath(path if kind == FOLDER else path.parent))
    existing = _nearest_existing(folder)
    new = []
    while folder != existing:
        new.append(folder)
        folder = folder.parent
    try:
        yield path
    except BaseException:
        for d in new:  # deepest first
            try:
                d.rmdir()
            except OSError:  # not empty (or gone): keep it, and its parents
                break
        raise


@contextmanager
def guarded_outputs(args: argparse.Namespace) -> Iterator[None]:
    """:func:`guard_output` for every output the command declared
    (:func:`declare_outputs`) and was given."""
    with ExitStack() as stack:
        for dest, (option, kind) in (getattr(args, "outputs", None) or {}).items():
            value = getattr(args, dest, None)
            if value is not None:
                stack.enter_context(guard_output(value, option, kind))
        yield


# ------------------------------------------------------------------------------ options
def add_progress_option(parser: argparse.ArgumentParser) -> None:
    """``--no-progress``: hide the progress bar(s)."""
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def with_options(config, args: argparse.Namespace, **fields: str):
    """``config`` (a dataclass with a ``progress`` field) with the options the user gave.

    Each keyword maps a field of ``config`` to the name of an ``args`` attribute; the
    field takes the option's value unless it was not given (None or empty), and
    ``--no-progress`` sets ``progress`` False.
    """
    changes = {name: getattr(args, option) for name, option in fields.items()
               if getattr(args, option) is not None and getattr(args, option) != ""}
    if getattr(args, "no_progress", False):
        changes["progress"] = False
    return dataclasses.replace(config, **changes)


def add_checkpoint_option(parser: argparse.ArgumentParser) -> None:
    """``--checkpoint PATH``: the network checkpoint (default None: the shipped model)."""
    parser.add_argument("--checkpoint", default=None, metavar="PATH",
                        help="network checkpoint (default: the shipped model pdcmap/models/default.pt)")
