"""The map file format: a map's state in a versioned, checksummed binary file.

File layout (all integers little-endian)::

    offset  size  content
    0       8     magic  b"\\x89PDCMAP\\n"  (the high byte and the LF catch text-mode
                  transfers, as PNG's signature does)
    8       4     format version, uint32 (currently 1)
    12      8     header length H in bytes, uint64
    20      H     header: UTF-8 JSON (format name, pdcmap version, map config, the
                  list of arrays with dtype/shape/offset/nbytes, the JSON scalars of the
                  state, payload length)
    20+H    P     payload: the arrays' raw C-order bytes, each starting on a 64-byte
                  boundary relative to the payload start
    20+H+P  32    SHA-256 of every byte before it

:func:`save_state` writes a state dict (arrays and scalars), :func:`load_state` reads
it back; arrays keep their dtype, shape and bytes, NumPy scalars their dtype, Python
scalars (and JSON-able containers) their value, so a round trip is exact. Writes are
atomic (:func:`pdcmap.io_utils.atomic_open`): a failure midway leaves any previous file
at the path untouched. A state value may also be a :class:`RowChunks`, an array that is
written a band of rows at a time, so a large map is saved without a second copy of its
cells in memory. The state of an :class:`~pdcmap.mapping.OccupancyMap` comes from
its ``state_dict()`` and goes back through ``from_state_dict``
(:func:`pdcmap.mapping.occupancy_map.save_map` and ``load_map``); this module knows
nothing of the map itself.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import struct
from collections.abc import Callable, Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from pdcmap.errors import MapFileError
from pdcmap.io_utils import atomic_open

MAGIC = b"\x89PDCMAP\n"
assert len(MAGIC) == 8
FORMAT_VERSION = 1
FORMAT_NAME = "pdcmap-occupancy-map"
_PREFIX = struct.Struct("<8sIQ")  # magic, version, header length
_DIGEST_SIZE = 32
_ALIGN = 64
# A header larger than this is certainly corruption, not a map (keeps a flipped length
# byte from making us allocate terabytes).
_MAX_HEADER = 1 << 30


@dataclasses.dataclass(frozen=True)
class RowChunks:
    """An array stored as if whole but produced a band of rows at a time.

    :func:`save_state` writes it exactly as it would write the concatenation of the
    bands (same header entry, same bytes), without ever holding the whole array.

    Attributes
    ----------
    dtype : numpy dtype
    shape : tuple of int
        Shape of the whole array; the bands split its first axis.
    bands : callable
        Called once per save; returns an iterable of C-contiguous arrays of ``dtype``
        whose shapes are ``(k, *shape[1:])`` and whose ``k`` sum to ``shape[0]``.
    """

    dtype: np.dtype
    shape: tuple[int, ...]
    bands: Callable[[], Iterable[np.ndarray]]

    @property
    def nbytes(self) -> int:
        return int(np.dtype(self.dtype).itemsize * int(np.prod(self.shape)))


def save_state(state: dict[str, Any], path: str | Path, map_type: str, config: Any = None) -> Path:
    """Write a map's state to ``path`` atomically.

    Parameters
    ----------
    state : dict[str, ndarray | RowChunks | scalar]
        The map's ``state_dict()``.
    path : str or Path
        Destination file (conventionally ``*.pdcmap``); parent folders are created.
    map_type : str
        Name of the map's class, stored in the header.
    config : dataclass, optional
        The map's configuration, stored as JSON metadata for people and tools.

    Returns
    -------
    Path
        The written path.

    Raises
    ------
    MapFileError
        If the state holds a value this format cannot store (e.g. an object array).
    """
    path = Path(path)
    arrays, scalars = _split_state(state, path)

    numpy_scalars = {name for name, value in state.items() if isinstance(value, np.generic)}
    entries = []
    offset = 0
    for name, array in arrays:
        offset = _aligned(offset)
        entries.append({
            "name": name,
            "kind": "scalar" if name in numpy_scalars else "array",
            "dtype": np.dtype(array.dtype).str,
            "shape": list(array.shape),
            "offset": offset,
            "nbytes": int(array.nbytes),
        })
        offset += array.nbytes
    payload_nbytes = offset

    header = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "pdcmap_version": _pdcmap_version(),
        "map_type": map_type,
        "config": _config_json(config),
        "scalars": scalars,
        "arrays": entries,
        "payload_nbytes": payload_nbytes,
    }
    try:
        header_bytes = json.dumps(header, sort_keys=True).encode("utf-8")
    except (TypeError, ValueError) as exc:
        raise MapFileError(path, f"map state cannot be stored as JSON metadata: {exc}") from None

    digest = hashlib.sha256()
    with atomic_open(path, "wb") as handle:
        def emit(data: bytes | memoryview) -> None:
            digest.update(data)
            handle.write(data)

        emit(_PREFIX.pack(MAGIC, FORMAT_VERSION, len(header_bytes)))
        emit(header_bytes)
        written = 0
        for entry, (_, array) in zip(entries, arrays):
            if entry["offset"] > written:
                emit(b"\0" * (entry["offset"] - written))
                written = entry["offset"]
            if isinstance(array, RowChunks):
                _emit_bands(array, emit, path, entry["name"])
            else:
                emit(_array_bytes(array))
            written += entry["nbytes"]
        handle.write(digest.digest())
    return path


def load_state(path: str | Path) -> dict[str, Any]:
    """Read and verify a map file written by :func:`save_state`; the state dict.

    Raises
    ------
    MapFileError
        If the file is missing, not a pdcmap map, of an unknown version, truncated,
        or corrupt (checksum mismatch, malformed header).
    """
    path = Path(path)
    header, payload = _read_verified(path)
    try:
        state: dict[str, Any] = {}
        for name, value in header["scalars"].items():
            state[name] = _decode_json_scalar(value)
        for entry in header["arrays"]:
            dtype = np.dtype(entry["dtype"])
            shape = tuple(int(s) for s in entry["shape"])
            start, nbytes = int(entry["offset"]), int(entry["nbytes"])
            if start < 0 or start + nbytes > len(payload) or nbytes != dtype.itemsize * int(np.prod(shape)):
                raise ValueError(f"array {entry['name']!r} does not fit the payload")
            array = np.frombuffer(payload[start:start + nbytes], dtype=dtype).reshape(shape).copy()
            state[entry["name"]] = array[()] if entry["kind"] == "scalar" else array
    except (KeyError, ValueError, TypeError, AttributeError) as exc:
        raise MapFileError(path, f"corrupt: malformed header ({exc})") from None
    return state


def read_header(path: str | Path) -> dict[str, Any]:
    """The JSON header of a map file (config, arrays, versions), after full verification."""
    return _read_verified(Path(path))[0]


def _read_verified(path: Path) -> tuple[dict[str, Any], memoryview]:
    """Header and payload of a map file whose magic, version, length and checksum are good."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MapFileError(path, "map file not found") from None
    except IsADirectoryError:
        raise MapFileError(path, "is a folder, not a map file") from None
    except OSError as exc:
        raise MapFileError(path, f"cannot read map file: {exc.strerror or exc}") from None

    if not data:
        raise MapFileError(path, "empty file (0 bytes), not a map")
    if len(data) < len(MAGIC) and MAGIC.startswith(data):
        raise MapFileError(path, f"truncated: {len(data)} bytes, shorter than the file prefix")
    if data[: len(MAGIC)] != MAGIC:
        raise MapFileError(path, "not a pdcmap map file (wrong magic bytes)")
    if len(data) < _PREFIX.size:
        raise MapFileError(path, f"truncated: {len(data)} bytes, shorter than the file prefix")
    _, version, header_len = _PREFIX.unpack_from(data, 0)
    if version != FORMAT_VERSION:
        raise MapFileError(
            path, f"unsupported map format version {version} (this pdcmap reads version {FORMAT_VERSION})"
        )
    if header_len > _MAX_HEADER:
        raise MapFileError(path, f"corrupt: header length {header_len} is implausible")
    header_end = _PREFIX.size + header_len
    if len(data) < header_end + _DIGEST_SIZE:
        raise MapFileError(
            path, f"truncated or corrupt: {len(data)} bytes, but the header length field needs "
            f"at least {header_end + _DIGEST_SIZE}")
    try:
        header = json.loads(data[_PREFIX.size:header_end].decode("utf-8"))
        payload_nbytes = int(header["payload_nbytes"])
    except (UnicodeDecodeError, ValueError, KeyError, TypeError):
        header = None
    expected = None if header is None else header_end + payload_nbytes + _DIGEST_SIZE
    if expected is not None and len(data) < expected:
        raise MapFileError(path, f"truncated: {len(data)} bytes, expected {expected}")
    body_end = len(data) - _DIGEST_SIZE
    if hashlib.sha256(memoryview(data)[:body_end]).digest() != data[body_end:]:
        raise MapFileError(path, "corrupt: SHA-256 checksum mismatch")
    if expected is not None and len(data) != expected:
        raise MapFileError(path, f"corrupt: {len(data)} bytes, expected {expected}")
    if header is None:
        raise MapFileError(path, "corrupt: malformed header")
    if header.get("format") != FORMAT_NAME:
        raise MapFileError(path, f"not a pdcmap map file (format {header.get('format')!r})")
    return header, memoryview(data)[header_end:body_end]


# --------------------------------------------------------------------------- helpers


def _emit_bands(array: RowChunks, emit: Callable[[memoryview], None], path: Path, name: str) -> None:
    """Write a :class:`RowChunks` band by band, checking that the bands make up its shape."""
    dtype, rows = np.dtype(array.dtype), 0
    for band in array.bands():
        if band.dtype != dtype or band.shape[1:] != tuple(array.shape[1:]) or not band.flags.c_contiguous:
            raise MapFileError(path, f"state entry {name!r}: a band of {band.dtype} {band.shape} does not fit "
                               f"{dtype} {tuple(array.shape)}")
        rows += band.shape[0]
        if rows > array.shape[0]:
            break
        if band.size:
            emit(_array_bytes(band))
    if rows != array.shape[0]:
        raise MapFileError(path, f"state entry {name!r}: bands hold {rows} rows, expected {array.shape[0]}")


def _split_state(state: dict[str, Any], path: Path) -> tuple[list[tuple[str, np.ndarray]], dict[str, Any]]:
    """Arrays (and NumPy scalars as 0-d arrays) for the payload; the rest as JSON."""
    if not isinstance(state, dict):
        raise MapFileError(path, f"state_dict() returned {type(state).__name__}, expected dict")
    arrays: list[tuple[str, np.ndarray]] = []
    scalars: dict[str, Any] = {}
    for name, value in state.items():
        if not isinstance(name, str):
            raise MapFileError(path, f"state key {name!r} is not a string")
        if isinstance(value, RowChunks):
            if np.dtype(value.dtype).hasobject or not value.shape:
                raise MapFileError(path, f"state entry {name!r} has unstorable dtype {value.dtype} or no rows")
            arrays.append((name, value))
        elif isinstance(value, (np.ndarray, np.generic)):
            array = np.asarray(value)
            if array.dtype.hasobject or array.dtype.kind not in "biufc?SUV":
                raise MapFileError(path, f"state entry {name!r} has unstorable dtype {array.dtype}")
            # (np.ascontiguousarray would turn a 0-d array into a 1-d one)
            arrays.append((name, array if array.flags.c_contiguous else array.copy(order="C")))
        else:
            scalars[name] = _encode_json_scalar(value, name, path)
    return arrays, scalars


def _encode_json_scalar(value: Any, name: str, path: Path) -> Any:
    # Tuples would come back as lists from JSON; tag them so the round trip is exact.
    if isinstance(value, tuple):
        return {"__tuple__": [_encode_json_scalar(v, name, path) for v in value]}
    if isinstance(value, list):
        return [_encode_json_scalar(v, name, path) for v in value]
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise MapFileError(path, f"state entry {name!r}: dict keys must be strings")
        return {"__dict__": {k: _encode_json_scalar(v, name, path) for k, v in value.items()}}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise MapFileError(path, f"state entry {name!r} of type {type(value).__name__} cannot be stored")


def _decode_json_scalar(value: Any) -> Any:
    if isinstance(value, dict):
        if "__tuple__" in value:
            return tuple(_decode_json_scalar(v) for v in value["__tuple__"])
        return {k: _decode_json_scalar(v) for k, v in value["__dict__"].items()}
    if isinstance(value, list):
        return [_decode_json_scalar(v) for v in value]
    return value


def _array_bytes(array: np.ndarray) -> memoryview:
    """The raw C-order bytes of a contiguous array (no copy)."""
    return memoryview(array.reshape(-1).view(np.uint8))


def _aligned(offset: int) -> int:
    return (offset + _ALIGN - 1) // _ALIGN * _ALIGN


def _config_json(config: Any) -> Any:
    if config is None:
        return None
    if dataclasses.is_dataclass(config):
        config = dataclasses.asdict(config)
    try:
        json.dumps(config)
    except (TypeError, ValueError):
        return repr(config)
    return config


def _pdcmap_version() -> str:
    try:
        return metadata.version("pdcmap")
    except Exception:  # noqa: BLE001 - metadata is informative only
        return "unknown"
