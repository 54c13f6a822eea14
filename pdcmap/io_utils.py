"""Small file helpers shared by every part: atomic writes, PNG images, PNG or JPEG figures,
text files read with errors that name the file, optional YAML files, JSON-plain values.

Writing to a temporary file in the destination folder and renaming it means a crash or
kill mid-write never leaves a half-written file where a good one was.
"""

from __future__ import annotations

import dataclasses
import io
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, Iterator

import numpy as np
import yaml
from PIL import Image

from pdcmap.errors import DataError


@contextmanager
def atomic_open(path: str | Path, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success rename it onto ``path``.

    On an exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    # mkstemp creates files readable by the owner only; give the result the permissions
    # an ordinary open() would (0666 less the umask).
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as handle:
        handle.write(data)


def write_figure_png(path: str | Path, fig, **savefig_kwargs) -> Path:
    """Save a matplotlib figure as PNG at ``path`` atomically (a killed or failed save
    leaves any earlier file as it was); ``savefig_kwargs`` go to ``Figure.savefig``."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", **savefig_kwargs)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)


#: The image formats :func:`write_figure` writes, by file suffix (lower case).
FIGURE_FORMATS = {".png": "png", ".jpg": "jpeg", ".jpeg": "jpeg"}


def figure_format(path: str | Path) -> str:
    """The format :func:`write_figure` writes ``path`` in, from its suffix: ``"png"``
    or ``"jpeg"``.

    Raises
    ------
    DataError
        For any other suffix.
    """
    path = Path(path)
    try:
        return FIGURE_FORMATS[path.suffix.lower()]
    except KeyError:
        raise DataError(path, f"cannot write a figure as {path.suffix or 'a file without suffix'!r}: "
                              f"name it {', '.join(FIGURE_FORMATS)}") from None


def write_figure(path: str | Path, fig, **savefig_kwargs) -> Path:
    """Save a matplotlib figure at ``path`` atomically, as PNG or JPEG according to the
    suffix (:func:`figure_format`); ``savefig_kwargs`` go to ``Figure.savefig``."""
    fmt = figure_format(path)
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, **savefig_kwargs)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)


def write_image_png(path: str | Path, image: np.ndarray) -> Path:
    """Save an image array as PNG at ``path`` atomically (PIL's encoder).

    Parameters
    ----------
    path : str or Path
    image : ndarray, (H, W, 3) or (H, W)
        Converted to uint8 (RGB or grey).
    """
    buffer = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(buffer, format="PNG")
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def read_text(path: str | Path, what: str = "file") -> str:
    """The text (UTF-8) of the file ``path``, ``what`` naming it in errors.

    Raises
    ------
    DataError
        Naming the file and why it cannot be read: it does not exist, is a folder,
        permission is denied (on the file or a folder above it), any other operating
        system error, or it is not text.
    """
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(path, f"{what} does not exist") from None
    except IsADirectoryError:
        raise DataError(path, f"expected the {what}, found a folder") from None
    except PermissionError:
        raise DataError(path, f"permission denied: cannot read the {what}") from None
    except OSError as exc:
        raise DataError(path, f"cannot read the {what} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise DataError(path, f"{what} is not text (byte {exc.start} is not UTF-8)") from None


def read_optional_yaml_dict(path: str | Path) -> dict:
    """The mapping an optional YAML file holds; ``{}`` if the file is absent or holds no mapping.

    Raises
    ------
    DataError
        If the file exists but is not valid YAML.
    """
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        data = yaml.safe_load(read_text(path, "YAML file"))
    except yaml.YAMLError as exc:
        raise DataError(path, f"not valid YAML ({exc})") from None
    return data if isinstance(data, dict) else {}


def to_plain(obj: Any) -> Any:
    """``obj`` as plain JSON values: dataclasses and dicts become dicts (string keys),
    tuples and arrays lists, NumPy scalars Python numbers, non-finite floats strings
    (``"inf"``, ``"nan"``); anything else is returned as it is."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj
