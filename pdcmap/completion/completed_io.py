"""Completed sequences on disk: what ``pdcmap complete`` writes and how to read it back.

A completion folder holds, for every frame of the source sequence (keyed by its depth
timestamp, written ``%.6f``):

- ``depth_completed/<ts>.png``: completed depth, uint16 = metres * depth_scale
  (0 = no value; the TUM scale 5000 unless the source's own scale is smaller, e.g.
  2000 for synthetic rooms up to 15 m, so that no range is lost);
- ``sigma/<ts>.png``: the predicted standard deviation, uint16 at the same scale
  (0 where the completed depth is 0; saturated at 65535 for sigmas beyond the range);
- ``depth_completed.txt``, ``sigma.txt``: TUM index files (``timestamp filename``);
- with a lower bound (``pdcmap complete --lower-bound Q``, a calibrated model):
  ``lower_bound/<ts>.png`` (uint16 at the same scale: the depth below which the true
  depth lies with probability ``Q``, 0 where the completed depth is 0) and
  ``lower_bound.txt``; ``completion.yaml`` then names ``lower_bound_q``;
- with the beyond-range classifier (``pdcmap complete`` writes it unless
  ``--no-range-floor``): ``beyond_range/<ts>.png`` (uint16 = probability * 65535 that
  the pixel's surface lies beyond the sensor's range, :mod:`pdcmap.completion.beyond_range`)
  and ``beyond_range.txt``; ``completion.yaml`` then names the classifier file and its
  SHA-256 (``beyond_range``), so that the fusion's range floor reads the probability
  here instead of running the network again at map time;
- ``completion.yaml``: format, version, method, checkpoint, source, depth scale,
  camera, frame count and a fingerprint of the source's timestamps, and whether the
  run finished;
- ``frames.sha256``: one line per frame, ``timestamp inputs others depth sigma``: the
  SHA-256 of the source frame's colour and depth (what the completion is computed
  from), of the rest of the source frame (pose, timestamp, ground truth: what the copy
  holds), and of the two PNG files as written (see :class:`SourceDigests`), plus that
  of the lower-bound PNG and of the beyond-range PNG where there are (``-`` for no
  lower bound before a beyond-range digest);
- unless written with ``copy_source=False``: the source frames themselves in the pdcmap
  layout (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``, ``intrinsics.txt``, ground
  truth if any, ``scene.ply`` / ``meta.yaml`` if the source has them), so that
  :func:`pdcmap.data.layout.read_layout` opens the folder as an ordinary sequence.
  Without the copy, :func:`read_completion` opens the source named in
  ``completion.yaml``.

Writing is resumable: each image is written atomically, and its record appended once
both are written. A resumed run keeps a frame only if its record is there, the source
frame still has the recorded colour and depth, and both images still have the recorded
bytes; any other frame is computed again (a changed source, a truncated or damaged
image). A finished copy of the source is kept only if no source frame changed. The
index files and ``complete: true`` are written last, so an interrupted folder is never
mistaken for a finished one. :func:`read_completion`
returns a :class:`CompletionSequence` whose frames carry ``extras['depth_completed']``
and ``extras['sigma']`` (and ``extras['lower_bound']``, ``extras['beyond_range']``
where written); a folder that is unfinished, has fewer frames than its source,
images of another resolution, or does not match the sequence it is used with (other
timestamps, or a frame whose colour or depth differ from the recorded ones) is a
:class:`~pdcmap.errors.DataError` that says so.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm

from pdcmap.completion.methods import Completer, complete_many
from pdcmap.data.frame import FRAME_PARTS, Frame, Intrinsics, Sequence, frame_digest, path_name
from pdcmap.data.imageio import (SATURATED_DEPTH, decode_depth, encode_depth, read_depth_png, read_uint16_png,
                                 write_depth_png, write_png)
from pdcmap.data.layout import LayoutWriter, read_layout
from pdcmap.data.open import open_sequence
from pdcmap.data.poses import format_timestamp
from pdcmap.data.tum import read_index
from pdcmap.errors import DataError
from pdcmap.io_utils import atomic_write_bytes, atomic_write_text, read_text

FORMAT = "pdcmap-completion"
VERSION = 1
META_FILE = "completion.yaml"
DEPTH_DIR = "depth_completed"
SIGMA_DIR = "sigma"
LOWER_DIR = "lower_bound"
BEYOND_DIR = "beyond_range"
DEPTH_INDEX = "depth_completed.txt"
SIGMA_INDEX = "sigma.txt"
LOWER_INDEX = "lower_bound.txt"
BEYOND_INDEX = "beyond_range.txt"
#: uint16 code of probability 1 in the beyond-range PNGs.
PROBABILITY_SCALE = 65535.0
RECORDS_FILE = "frames.sha256"
TUM_DEPTH_SCALE = 5000.0
_RECORDS_HEADER = ("# pdcmap completion records: SHA-256 of each frame's source and of its written images\n"
                   "# timestamp inputs(rgb,depth) others(pose,timestamp,ground truth) depth_png sigma_png "
                   "[lower_bound_png|-] [beyond_range_png]\n")
_NO_DIGEST = "-"
# Files of the copied source layout (pdcmap.data.layout) a completion folder may hold.
_LAYOUT_ENTRIES = ("rgb.txt", "depth.txt", "depth_gt.txt", "groundtruth.txt", "intrinsics.txt", "scene.ply",
                   "meta.yaml", "rgb", "depth", "depth_gt", "normals_gt", "boundary_gt", "material", "hole_cause")


def completion_depth_scale(source_scale: float | None) -> float:
    """Scale of the completed depth PNGs: 5000 (TUM), or the source's if it is smaller."""
    if source_scale is None or not np.isfinite(source_scale) or source_scale <= 0:
        return TUM_DEPTH_SCALE
    return min(TUM_DEPTH_SCALE, float(source_scale))


def encode_sigma(sigma: np.ndarray, depth: np.ndarray, scale: float) -> np.ndarray:
    """Quantise sigma (m) to uint16: 0 where ``depth`` has no value, else 1..65535.

    A non-finite or out-of-range sigma saturates at 65535 ("as uncertain as can be
    stored"), never at 0, which would read as "no sigma".
    """
    s = np.asarray(sigma, dtype=np.float64) * float(scale)
    has_depth = np.isfinite(depth) & (np.asarray(depth) > 0)
    s = np.where(np.isfinite(s), s, 65535.0)
    out = np.clip(np.rint(s), 1, 65535).astype(np.uint16)
    out[~has_depth] = 0
    return out


def decode_sigma(raw: np.ndarray, scale: float) -> np.ndarray:
    """Inverse of :func:`encode_sigma`: float32 metres, inf where the file holds 0."""
    raw = np.asarray(raw)
    sigma = raw.astype(np.float32) / np.float32(scale)
    sigma[raw == 0] = np.inf
    return sigma


def encode_probability(p: np.ndarray) -> np.ndarray:
    """Quantise a probability image to uint16 (0..65535; NaN as 0)."""
    p = np.nan_to_num(np.asarray(p, dtype=np.float64), nan=0.0)
    return np.rint(np.clip(p, 0.0, 1.0) * PROBABILITY_SCALE).astype(np.uint16)


def decode_probability(raw: np.ndarray) -> np.ndarray:
    """Inverse of :func:`encode_probability`: float32 in [0, 1]."""
    return (np.asarray(raw).astype(np.float64) / PROBABILITY_SCALE).astype(np.float32)


def stamps_of(sequence: Sequence) -> list[str]:
    """The frames' timestamps as written in index files (``%.6f``), checked increasing."""
    stamps = [format_timestamp(float(t)) for t in np.asarray(sequence.timestamps, dtype=np.float64)]
    values = [float(s) for s in stamps]
    for k in range(1, len(values)):
        if values[k] <= values[k - 1]:
            raise DataError(sequence.path,
                            f"frame timestamps must increase (frame {k}: {stamps[k]} after {stamps[k - 1]}); "
                            "a completion folder keys its images by timestamp")
    return stamps


def _fingerprint(stamps: list[str]) -> str:
    return hashlib.sha1("\n".join(stamps).encode()).hexdigest()


def _read_meta(path: Path) -> dict[str, Any]:
    meta_path = path / META_FILE
    if not path.is_dir():
        raise DataError(path, "completion folder does not exist" if not path.exists()
                        else "expected a completion folder, found a file")
    if not meta_path.is_file():
        raise DataError(path, f"not a completion folder (no {META_FILE}; it is written by `pdcmap complete`)")
    try:
        meta = yaml.safe_load(read_text(meta_path, "completion description"))
    except yaml.YAMLError as exc:
        raise DataError(meta_path, f"not valid YAML ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DataError(meta_path, f"not a pdcmap completion description (format is not {FORMAT!r})")
    if meta.get("version") != VERSION:
        raise DataError(meta_path, f"completion format version {meta.get('version')!r} is not supported "
                                   f"(this pdcmap reads version {VERSION})")
    for key in ("depth_scale", "width", "height", "n_frames", "stamps_sha1", "complete"):
        if key not in meta:
            raise DataError(meta_path, f"missing key {key!r}")
    return meta


def _write_meta(path: Path, meta: dict[str, Any]) -> None:
    atomic_write_text(path / META_FILE, yaml.safe_dump(meta, sort_keys=False))


def _write_index(path: Path, header: str, folder: str, stamps: list[str], scale: float) -> None:
    lines = [f"# {header}", f"# depth_scale {scale:g}", "# timestamp filename"]
    lines += [f"{s} {folder}/{s}.png" for s in stamps]
    atomic_write_text(path, "\n".join(lines) + "\n")


#: Parts of a source frame a completion is computed from: a change redoes the frame.
COMPLETION_INPUTS = ("rgb", "depth")
_OTHER_PARTS = tuple(p for p in FRAME_PARTS if p not in COMPLETION_INPUTS)

# Why a resumed run computes a frame (again); the keys of CompletionSummary.redone.
NOT_WRITTEN = "not written yet"
NO_RECORD = "no record of its source"
SOURCE_CHANGED = "source changed"
OUTPUT_DAMAGED = "output damaged"
NO_PROBABILITY = "no beyond-range probability"


@dataclass(frozen=True)
class SourceDigests:
    """SHA-256 digests (:func:`pdcmap.data.frame.frame_digest`) of a source frame.

    Attributes
    ----------
    inputs : str
        Of its colour and depth (:data:`COMPLETION_INPUTS`) as the copy of the source
        stores them (depth quantised to the copy's depth scale), so that the source and
        its copy give the same digest: what the completion is computed from.
    others : str
        Of the rest (pose, timestamp, ground truth): what the copy of the source holds
        beside them.
    """

    inputs: str
    others: str

    @classmethod
    def of(cls, frame: Frame, depth_scale: float) -> "SourceDigests":
        """The digests of ``frame``, whose copy stores depth at ``depth_scale`` units/m."""
        return cls(inputs_digest(frame, depth_scale), frame_digest(frame, _OTHER_PARTS))


def inputs_digest(frame: Frame, depth_scale: float) -> str:
    """:attr:`SourceDigests.inputs` of ``frame``: the SHA-256 of its colour and of its
    depth quantised to ``depth_scale`` (what a copy at that scale reads back)."""
    stored = decode_depth(encode_depth(frame.depth, depth_scale), depth_scale)
    return frame_digest(frame.with_depth(stored), COMPLETION_INPUTS)


@dataclass(frozen=True)
class _Record:
    source: SourceDigests
    depth_sha256: str
    sigma_sha256: str
    lower_sha256: str | None = None
    beyond_sha256: str | None = None

    def line(self, stamp: str) -> str:
        extra = ""
        if self.lower_sha256 or self.beyond_sha256:
            extra = f" {self.lower_sha256 or _NO_DIGEST}"
        if self.beyond_sha256:
            extra += f" {self.beyond_sha256}"
        return f"{stamp} {self.source.inputs} {self.source.others} {self.depth_sha256} {self.sigma_sha256}{extra}\n"


def _file_sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _read_records(path: Path) -> dict[str, _Record]:
    """The records of ``frames.sha256`` by timestamp (a later line wins; a line that is
    not five to seven fields, as a kill mid-append leaves, is ignored: its frame is redone)."""
    records: dict[str, _Record] = {}
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except FileNotFoundError:
        return records
    except OSError as exc:
        raise DataError(path, f"cannot read the completion records ({exc.strerror or exc})") from None
    for line in text.splitlines():
        fields = line.split()
        if (line.startswith("#") or len(fields) not in (5, 6, 7) or not all(len(f) == 64 for f in fields[1:5])
                or not all(len(f) == 64 or f == _NO_DIGEST for f in fields[5:])):
            continue
        stamp, inputs, others, depth, sigma = fields[:5]
        lower, beyond = (None if f == _NO_DIGEST else f for f in (fields[5:] + [_NO_DIGEST] * 2)[:2])
        records[stamp] = _Record(SourceDigests(inputs, others), depth, sigma, lower, beyond)
    return records


class CompletionWriter:
    """Writes the completed depth and sigma of a sequence's frames, resumably.

    Each frame's images are recorded with the digests of its source frame and of the
    files (``frames.sha256``); :meth:`redo_reason` tells a resumed run which frames it
    can keep.

    Parameters
    ----------
    out_dir : str or Path
        The completion folder. It must be empty, absent, or a completion folder of the
        same source, method and camera (then finished frames are kept) unless
        ``overwrite``; a folder holding anything else is never touched.
    stamps : list of str
        Timestamps of every source frame (``%.6f``, increasing).
    intrinsics : Intrinsics
        Camera of the source (the images' size).
    depth_scale : float
        Units per metre of the PNGs.
    info : dict
        Free-form description stored in ``completion.yaml``; ``method``, ``checkpoint``
        and ``source`` must match on resume.
    overwrite : bool
        Delete an earlier completion in ``out_dir`` first.
    lower_bound_q : float, optional
        Also write a lower-bound image per frame (:meth:`write`'s ``lower``) at this
        level.
    beyond_range : dict, optional
        Also write a beyond-range probability image per frame (:meth:`write`'s
        ``beyond``) of this classifier (``{"classifier": name, "sha256": digest}``,
        stored as ``completion.yaml``'s ``beyond_range``).
    """

    _MATCH_KEYS = ("method", "checkpoint", "calibration", "lower_bound_head", "lower_bound_q", "beyond_range",
                   "source", "depth_scale", "width", "height", "n_frames", "stamps_sha1")

    def __init__(self, out_dir: str | Path, stamps: list[str], intrinsics: Intrinsics,
                 depth_scale: float = TUM_DEPTH_SCALE, info: dict[str, Any] | None = None,
                 overwrite: bool = False, lower_bound_q: float | None = None,
                 beyond_range: dict[str, str] | None = None):
        self.out_dir = Path(out_dir)
        self.stamps = list(stamps)
        if len(set(self.stamps)) != len(self.stamps):
            raise ValueError("frame timestamps must be unique")
        self.shape = intrinsics.shape
        self.depth_scale = float(depth_scale)
        i = intrinsics
        self.meta: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            **{k: v for k, v in (info or {}).items() if k not in ("format", "version")},
            "depth_scale": self.depth_scale,
            "width": int(i.width),
            "height": int(i.height),
            "intrinsics": [float(i.fx), float(i.fy), float(i.cx), float(i.cy)],
            "n_frames": len(self.stamps),
            "first_timestamp": self.stamps[0] if self.stamps else None,
            "last_timestamp": self.stamps[-1] if self.stamps else None,
            "stamps_sha1": _fingerprint(self.stamps),
            "copied_source": bool((info or {}).get("copied_source", False)),
            # Depth scale of the copy of the source, and of the recorded source digests.
            "source_depth_scale": float((info or {}).get("source_depth_scale") or TUM_DEPTH_SCALE),
            "complete": False,
        }
        for key in ("method", "checkpoint", "source"):
            self.meta.setdefault(key, None)
        self.lower_bound_q = None if lower_bound_q is None else float(lower_bound_q)
        if self.lower_bound_q is not None:
            self.meta["lower_bound_q"] = self.lower_bound_q
        self.beyond_range = dict(beyond_range) if beyond_range is not None else None
        if self.beyond_range is not None:
            self.meta["beyond_range"] = self.beyond_range
        #: The description found in ``out_dir`` when resuming (None for a fresh folder).
        self.previous: dict[str, Any] | None = None
        self._prepare(overwrite)
        (self.out_dir / DEPTH_DIR).mkdir(parents=True, exist_ok=True)
        (self.out_dir / SIGMA_DIR).mkdir(parents=True, exist_ok=True)
        if self.lower_bound_q is not None:
            (self.out_dir / LOWER_DIR).mkdir(parents=True, exist_ok=True)
        if self.beyond_range is not None:
            (self.out_dir / BEYOND_DIR).mkdir(parents=True, exist_ok=True)
        _write_meta(self.out_dir, self.meta)
        self._records_path = self.out_dir / RECORDS_FILE
        self._records = _read_records(self._records_path) if self.previous is not None else {}
        self._start_records()

    def _prepare(self, overwrite: bool) -> None:
        out = self.out_dir
        if out.exists() and not out.is_dir():
            raise DataError(out, "output path exists and is not a folder")
        if not out.exists():
            return
        meta_path = out / META_FILE
        if not meta_path.is_file():
            entries = [p.name for p in out.iterdir()]
            if entries:
                raise DataError(out, f"folder is not empty and is not a completion folder ({', '.join(sorted(entries)[:3])}"
                                     " ...); choose another output folder")
            return
        old = _read_meta(out)
        if overwrite:
            self._clear()
            return
        self.previous = old
        # A folder may gain the beyond-range probabilities (its frames are then computed
        # again) or lose them; another classifier's are refused like any other change.
        adds_or_drops = {"beyond_range"} if old.get("beyond_range") is None or self.meta.get("beyond_range") is None \
            else set()
        different = [k for k in self._MATCH_KEYS if old.get(k) != self.meta.get(k) and k not in adds_or_drops]
        if different:
            shown = ", ".join(f"{k}: {old.get(k)!r} -> {self.meta.get(k)!r}" for k in different[:3])
            raise DataError(out, f"holds a completion made differently ({shown}); use --overwrite "
                                 "(overwrite=True) to replace it, or choose another output folder")
        if self.meta.get("beyond_range") is None and old.get("beyond_range") is not None:
            if (out / BEYOND_DIR).is_dir() and not (out / BEYOND_DIR).is_symlink():
                shutil.rmtree(out / BEYOND_DIR)
            (out / BEYOND_INDEX).unlink(missing_ok=True)

    def _clear(self) -> None:
        # Only called on a folder holding our completion.yaml: everything of the
        # completion and of its source copy goes, other files stay.
        out = self.out_dir
        for name in (DEPTH_DIR, SIGMA_DIR, LOWER_DIR, BEYOND_DIR, *_LAYOUT_ENTRIES):
            if (out / name).is_dir() and not (out / name).is_symlink():
                shutil.rmtree(out / name)
        for name in (DEPTH_INDEX, SIGMA_INDEX, LOWER_INDEX, BEYOND_INDEX, RECORDS_FILE, META_FILE,
                     *_LAYOUT_ENTRIES):
            if (out / name).is_file() or (out / name).is_symlink():
                (out / name).unlink()

    def _paths(self, index: int) -> tuple[Path, Path]:
        stamp = self.stamps[index]
        return self.out_dir / DEPTH_DIR / f"{stamp}.png", self.out_dir / SIGMA_DIR / f"{stamp}.png"

    def _lower_path(self, index: int) -> Path:
        return self.out_dir / LOWER_DIR / f"{self.stamps[index]}.png"

    def _beyond_path(self, index: int) -> Path:
        return self.out_dir / BEYOND_DIR / f"{self.stamps[index]}.png"

    def _start_records(self) -> None:
        # Appends go after a complete line: a line torn by a kill must not swallow the next.
        path = self._records_path
        if not path.is_file() or path.stat().st_size == 0:
            atomic_write_text(path, _RECORDS_HEADER + "".join(r.line(s) for s, r in self._records.items()))
            return
        with open(path, "rb") as handle:
            handle.seek(-1, os.SEEK_END)
            torn = handle.read(1) != b"\n"
        if torn:
            with open(path, "a", encoding="ascii") as handle:
                handle.write("\n")

    def is_done(self, index: int) -> bool:
        """Whether frame ``index`` has both images and a record (written by this run or
        an earlier one; :meth:`redo_reason` checks that they are still right)."""
        depth_path, sigma_path = self._paths(index)
        lower_ok = self.lower_bound_q is None or self._lower_path(index).is_file()
        beyond_ok = self.beyond_range is None or self._beyond_path(index).is_file()
        return (self.stamps[index] in self._records and depth_path.is_file() and sigma_path.is_file() and lower_ok
                and beyond_ok)

    def n_done(self) -> int:
        """Number of frames written so far."""
        return sum(self.is_done(i) for i in range(len(self.stamps)))

    def recorded_source(self, index: int) -> SourceDigests | None:
        """The digests of the source frame ``index``'s images were computed from, or None."""
        record = self._records.get(self.stamps[index])
        return record.source if record is not None else None

    def source_digests(self, frame: Frame) -> SourceDigests:
        """The digests of a source frame as this folder records them."""
        return SourceDigests.of(frame, self.meta["source_depth_scale"])

    def redo_reason(self, index: int, source: SourceDigests) -> str | None:
        """Why frame ``index`` must be computed (again), or None to keep its images.

        Parameters
        ----------
        index : int
        source : SourceDigests
            Of the source frame as it is now.

        Returns
        -------
        str or None
            :data:`NOT_WRITTEN`, :data:`NO_RECORD` (images of an interrupted write or of
            an older pdcmap), :data:`SOURCE_CHANGED` (the frame's colour or depth differ
            from the recorded ones), :data:`OUTPUT_DAMAGED` (an image is missing or
            not the recorded bytes: truncated, damaged) or :data:`NO_PROBABILITY` (the
            writer adds beyond-range probabilities to a folder written without them);
            None when everything matches.
        """
        depth_path, sigma_path = self._paths(index)
        record = self._records.get(self.stamps[index])
        if record is None:
            return NO_RECORD if depth_path.exists() or sigma_path.exists() else NOT_WRITTEN
        if record.source.inputs != source.inputs:
            return SOURCE_CHANGED
        if _file_sha256(depth_path) != record.depth_sha256 or _file_sha256(sigma_path) != record.sigma_sha256:
            return OUTPUT_DAMAGED
        if self.lower_bound_q is not None and (record.lower_sha256 is None
                                               or _file_sha256(self._lower_path(index)) != record.lower_sha256):
            return OUTPUT_DAMAGED
        if self.beyond_range is not None:
            if record.beyond_sha256 is None:
                return NO_PROBABILITY  # a folder written without them
            if _file_sha256(self._beyond_path(index)) != record.beyond_sha256:
                return OUTPUT_DAMAGED
        return None

    def keep(self, index: int, source: SourceDigests) -> None:
        """Keep frame ``index``'s images (:meth:`redo_reason` gave None) and record
        ``source`` as its source (its pose or ground truth may have changed)."""
        stamp = self.stamps[index]
        old = self._records[stamp]
        self._records[stamp] = _Record(source, old.depth_sha256, old.sigma_sha256, old.lower_sha256,
                                       old.beyond_sha256)

    def write(self, index: int, depth: np.ndarray, sigma: np.ndarray, source: SourceDigests,
              lower: np.ndarray | None = None, beyond: np.ndarray | None = None) -> None:
        """Write frame ``index``'s completed depth and sigma (metres), its lower
        bound (metres; required when the writer has ``lower_bound_q``) and its
        beyond-range probability (required when the writer has ``beyond_range``), each
        atomically, then record them with ``source``, the digests of the frame they
        come from."""
        depth = np.asarray(depth, dtype=np.float32)
        sigma = np.asarray(sigma, dtype=np.float32)
        if depth.shape != self.shape or sigma.shape != self.shape:
            raise ValueError(f"frame {index}: depth {depth.shape} / sigma {sigma.shape}, the camera is {self.shape}")
        if (lower is None) != (self.lower_bound_q is None):
            raise ValueError(f"frame {index}: a lower bound is " + ("missing" if lower is None else "not expected"))
        if lower is not None and np.shape(lower) != self.shape:
            raise ValueError(f"frame {index}: lower bound {np.shape(lower)}, the camera is {self.shape}")
        if (beyond is None) != (self.beyond_range is None):
            raise ValueError(f"frame {index}: a beyond-range probability is "
                             + ("missing" if beyond is None else "not expected"))
        if beyond is not None and np.shape(beyond) != self.shape:
            raise ValueError(f"frame {index}: beyond-range probability {np.shape(beyond)}, the camera is {self.shape}")
        depth_path, sigma_path = self._paths(index)
        # The stored depth decides where sigma is meaningful (out-of-range depth -> 0).
        stored = np.where(np.isfinite(depth) & (depth > 0) & (depth * self.depth_scale < SATURATED_DEPTH - 0.5),
                          depth, 0.0)
        write_png(sigma_path, encode_sigma(sigma, stored, self.depth_scale))
        write_depth_png(depth_path, stored, self.depth_scale)
        lower_sha = None
        if lower is not None:
            lower_path = self._lower_path(index)
            lb = np.where(stored > 0, np.maximum(np.nan_to_num(np.asarray(lower, np.float32), nan=0.0), 0.0), 0.0)
            write_depth_png(lower_path, lb, self.depth_scale)
            lower_sha = _file_sha256(lower_path)
        beyond_sha = None
        if beyond is not None:
            beyond_path = self._beyond_path(index)
            write_png(beyond_path, encode_probability(beyond))
            beyond_sha = _file_sha256(beyond_path)
        record = _Record(source, _file_sha256(depth_path), _file_sha256(sigma_path), lower_sha, beyond_sha)
        stamp = self.stamps[index]
        self._records[stamp] = record
        with open(self._records_path, "a", encoding="ascii") as handle:
            handle.write(record.line(stamp))
            handle.flush()
            os.fsync(handle.fileno())

    def close(self) -> None:
        """Write the records (one line per frame), the index files, and mark the folder
        complete.

        Raises
        ------
        DataError
            If some frame has not been written.
        """
        missing = [s for i, s in enumerate(self.stamps) if not self.is_done(i)]
        if missing:
            raise DataError(self.out_dir, f"{len(missing)} of {len(self.stamps)} frames are not written yet "
                                          f"(first: {missing[0]})")
        atomic_write_text(self._records_path, _RECORDS_HEADER + "".join(self._records[s].line(s) for s in self.stamps))
        _write_index(self.out_dir / DEPTH_INDEX, "completed depth maps", DEPTH_DIR, self.stamps, self.depth_scale)
        _write_index(self.out_dir / SIGMA_INDEX, "completion standard deviation (metres * depth_scale)",
                     SIGMA_DIR, self.stamps, self.depth_scale)
        if self.lower_bound_q is not None:
            _write_index(self.out_dir / LOWER_INDEX, f"lower bound at q = {self.lower_bound_q:g} (metres * depth_scale)",
                         LOWER_DIR, self.stamps, self.depth_scale)
        if self.beyond_range is not None:
            _write_index(self.out_dir / BEYOND_INDEX, "beyond-range probability (probability * 65535)",
                         BEYOND_DIR, self.stamps, PROBABILITY_SCALE)
        self.meta["complete"] = True
        self.meta["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        _write_meta(self.out_dir, self.meta)


@dataclass
class CompletionSummary:
    """What :func:`complete_sequence` did.

    Attributes
    ----------
    out_dir : Path
    n_frames : int
        Frames in the sequence.
    n_computed : int
        Frames completed by this run.
    n_resumed : int
        Frames already written by an earlier run and kept.
    redone : dict of str to int
        Frames an earlier run had written that were computed again, by reason
        (:data:`NO_RECORD`, :data:`SOURCE_CHANGED`, :data:`OUTPUT_DAMAGED`).
    seconds : float
        Wall time of the run.
    seconds_per_frame : float
        Completion time per computed frame (NaN if none was computed).
    """

    out_dir: Path
    n_frames: int
    n_computed: int
    n_resumed: int
    seconds: float
    seconds_per_frame: float
    redone: dict[str, int] = field(default_factory=dict)


def _source_path(sequence: Sequence) -> Path | None:
    return Path(sequence.path).resolve() if sequence.path is not None else None


def complete_sequence(
    sequence: Sequence,
    method: Completer,
    out_dir: str | Path,
    *,
    info: dict[str, Any] | None = None,
    batch_size: int = 1,
    overwrite: bool = False,
    copy_source: bool = True,
    progress: bool = True,
    lower_bound_q: float | None = None,
    beyond_range=None,
) -> CompletionSummary:
    """Complete every frame of ``sequence`` with ``method`` and write a completion folder.

    Parameters
    ----------
    sequence : Sequence
        Any readable sequence (``pdcmap.data.open.open_sequence``).
    method : Completer
        ``complete(rgb, depth) -> (depth, sigma)`` (a ``CompletionPipeline`` or a
        baseline), optionally with ``complete_batch``.
    out_dir : str or Path
    info : dict, optional
        Stored in ``completion.yaml``; give ``method`` and ``checkpoint`` so that a
        resume with other settings is refused.
    batch_size : int
        Frames per call of the method.
    overwrite : bool
        Replace an earlier completion in ``out_dir``.
    copy_source : bool
        Also write the source frames as a pdcmap layout into ``out_dir``.
    progress : bool
        Show a progress bar.
    lower_bound_q : float, optional
        Also write the lower bound at this level; ``method`` must then have
        ``complete_batch_with_bounds`` (a calibrated ``CompletionPipeline``).
    beyond_range : BeyondRangeSource, optional
        Also write each frame's beyond-range probability
        (:class:`~pdcmap.completion.sources.BeyondRangeSource`); when its pipeline is
        ``method`` itself (the network with the classifier attached), depth, sigma and
        the probability come from one pass of the network.

    Returns
    -------
    CompletionSummary

    Raises
    ------
    ValueError
        A lower bound asked of a method that gives none.
    """
    if batch_size < 1:
        raise ValueError(f"batch size must be at least 1, got {batch_size}")
    if (lower_bound_q is not None and getattr(method, "calibration", None) is None
            and getattr(method, "bound_head", None) is None):
        raise ValueError("a lower bound needs the network with a calibration (a checkpoint written by "
                         "`pdcmap calibrate`) or a lower-bound head (`pdcmap train-bound`); this method "
                         "has neither")
    out_dir = Path(out_dir)
    source = _source_path(sequence)
    if source is not None and out_dir.resolve() == (source if source.is_dir() else source.parent):
        raise DataError(out_dir, "the output folder is the source sequence's folder; choose another one")
    if len(sequence) == 0:
        raise DataError(source, "the sequence has no frames")
    stamps = stamps_of(sequence)
    source_scale = sequence.depth_scale
    info = dict(info or {})
    info.setdefault("source", str(source) if source is not None else sequence.name)
    info["copied_source"] = bool(copy_source)
    copy_scale = float(source_scale or TUM_DEPTH_SCALE)
    info["source_depth_scale"] = copy_scale
    writer = CompletionWriter(out_dir, stamps, sequence.intrinsics, completion_depth_scale(source_scale),
                              info=info, overwrite=overwrite, lower_bound_q=lower_bound_q,
                              beyond_range=beyond_range.record if beyond_range is not None else None)
    layout = None
    previous = writer.previous or {}
    checked: dict[int, tuple[SourceDigests, str | None]] = {}
    if previous.get("complete") and previous.get("copied_source"):
        # The finished copy stays valid if no source frame changed: check them all first.
        for i in tqdm(range(len(stamps)), desc="checking the earlier completion", unit="frame",
                      disable=not progress):
            digests = writer.source_digests(sequence[i])
            checked[i] = (digests, writer.redo_reason(i, digests))
        unchanged = all(writer.recorded_source(i) == digests for i, (digests, _) in checked.items())
        copy_source = not unchanged  # a stale copy is rewritten, whatever this run was asked
        info["copied_source"] = writer.meta["copied_source"] = True
    if copy_source:
        layout = LayoutWriter(out_dir, sequence.intrinsics, depth_scale=copy_scale, overwrite=True)
    name = str(info.get("method") or type(method).__name__)
    start = time.perf_counter()
    spent = 0.0
    computed = resumed = 0
    redone: Counter[str] = Counter()
    pending: list[tuple[int, Frame, SourceDigests]] = []

    def flush() -> None:
        nonlocal spent, computed
        if not pending:
            return
        t0 = time.perf_counter()
        rgbs, depths = [p[1].rgb for p in pending], [p[1].depth for p in pending]
        beyond: list = [None] * len(pending)
        shared = beyond_range is not None and beyond_range.pipeline is method and lower_bound_q is None
        if shared:  # one network pass for depth, sigma and the classifier
            outputs, beyond = [], []
            for d, s, p in method.complete_batch_with_beyond_range(rgbs, depths):
                outputs.append((d, s, None))
                beyond.append(p)
        elif lower_bound_q is None:
            outputs = [(d, s, None) for d, s in complete_many(
                method, rgbs, depths, name, intrinsics=[p[1].intrinsics for p in pending],
                poses=[p[1].T_WC for p in pending])]
        else:
            outputs = [(d, s, bounds[float(lower_bound_q)])
                       for d, s, bounds in method.complete_batch_with_bounds(rgbs, depths, (lower_bound_q,))]
        if beyond_range is not None and not shared:
            beyond = beyond_range.pipeline.beyond_range_batch(rgbs, depths)
        spent += time.perf_counter() - t0
        for (i, _, digests), (depth, sigma, lower), p in zip(pending, outputs, beyond):
            writer.write(i, depth, sigma, digests, lower, p)
        computed += len(pending)
        bar.update(len(pending))
        pending.clear()

    with tqdm(total=len(stamps), desc=f"complete ({name})", unit="frame", disable=not progress) as bar:
        for i in range(len(stamps)):
            frame = None
            if i in checked and layout is None:
                digests, reason = checked[i]
            else:
                frame = sequence[i]
                if layout is not None:
                    layout.write(frame)
                digests = writer.source_digests(frame)
                reason = writer.redo_reason(i, digests)
            if reason is None:
                writer.keep(i, digests)
                resumed += 1
                bar.update(1)
                continue
            if reason != NOT_WRITTEN:
                redone[reason] += 1
            pending.append((i, frame if frame is not None else sequence[i], digests))
            if len(pending) >= batch_size:
                flush()
        flush()
    if layout is not None:
        _copy_scene_files(sequence, layout)
        layout.close()
    writer.close()
    return CompletionSummary(out_dir, len(stamps), computed, resumed, time.perf_counter() - start,
                             spent / computed if computed else float("nan"), redone=dict(redone))


def _copy_scene_files(sequence: Sequence, layout: LayoutWriter) -> None:
    """Copy the source's true scene mesh and generator metadata, when it has them."""
    mesh = sequence.scene_mesh_path
    if mesh is not None and Path(mesh).is_file():
        atomic_write_bytes(layout.out_dir / "scene.ply", Path(mesh).read_bytes())
    meta = sequence.meta
    if isinstance(meta, dict) and meta:
        layout.write_meta(meta)


class CompletionSequence(Sequence):
    """A completion folder read back, lazily, as a sequence of completed frames.

    Frames are those of the source (the layout copy in the folder, the ``source``
    given, or the sequence named in ``completion.yaml``), with the completed depth in
    ``frame.extras['depth_completed']`` and sigma in ``frame.extras['sigma']`` (float32
    metres; sigma is inf where the completed depth is 0).

    Parameters
    ----------
    path : str or Path
        The completion folder.
    source : Sequence, optional
        The sequence the completion belongs to; checked to match (frame count,
        timestamps, image size).
    check_files : bool
        Check at opening that every indexed image exists.

    Raises
    ------
    DataError
        Not a completion folder, unfinished, fewer frames than the source, index files
        that disagree, or a source that does not match.
    """

    def __init__(self, path: str | Path, source: Sequence | None = None, check_files: bool = True):
        self.path = Path(path)
        self.meta = _read_meta(self.path)
        self.name = path_name(self.path)
        meta = self.meta
        n_expected = int(meta["n_frames"])
        if not meta["complete"]:
            depth_dir = self.path / DEPTH_DIR
            n_written = len(list(depth_dir.glob("*.png"))) if depth_dir.is_dir() else 0
            raise DataError(self.path, f"the completion is unfinished ({n_written} of {n_expected} frames written); "
                                       "run `pdcmap complete` again with the same options to resume it")
        self.depth_scale = float(meta["depth_scale"])
        self._shape = (int(meta["height"]), int(meta["width"]))
        depth_entries = read_index(self.path / DEPTH_INDEX, check_files)
        self.stamps = [e.stamp for e in depth_entries]
        if len(self.stamps) != n_expected or _fingerprint(self.stamps) != meta["stamps_sha1"]:
            raise DataError(self.path / DEPTH_INDEX, f"lists {len(self.stamps)} frames but the source sequence has "
                                                     f"{n_expected} (or other timestamps); the folder is incomplete "
                                                     "or was edited; run `pdcmap complete --overwrite`")
        self._depth_paths = [e.path for e in depth_entries]
        self._sigma_paths = self._channel_paths(SIGMA_INDEX, check_files)
        #: Level of the lower-bound images, or None when the folder has none.
        self.lower_bound_q = meta.get("lower_bound_q")
        self._lower_paths = self._channel_paths(LOWER_INDEX, check_files) if self.lower_bound_q is not None else None
        #: The beyond-range classifier of the probability images (``{"classifier", "sha256"}``),
        #: or None when the folder has none.
        self.beyond_range = meta.get("beyond_range")
        self._beyond_paths = self._channel_paths(BEYOND_INDEX, check_files) if self.beyond_range is not None else None
        self._records = _read_records(self.path / RECORDS_FILE)
        self._records_scale = meta.get("source_depth_scale")
        try:
            fx, fy, cx, cy = (float(v) for v in meta["intrinsics"])
            self._intrinsics = Intrinsics(fx, fy, cx, cy, self._shape[1], self._shape[0])
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(self.path / META_FILE, f"bad or missing camera 'intrinsics' ({exc})") from None
        self._source = source
        if source is not None:
            self.check_matches(source)

    def _channel_paths(self, index_file: str, check_files: bool) -> list[Path]:
        """The images an index file lists, which must be those of the depth index's frames."""
        entries = read_index(self.path / index_file, check_files)
        if [e.stamp for e in entries] != self.stamps:
            raise DataError(self.path / index_file, f"lists other frames than {DEPTH_INDEX} "
                                                    f"({len(entries)} vs {len(self.stamps)} entries)")
        return [e.path for e in entries]

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def timestamps(self) -> np.ndarray:
        return np.array([float(s) for s in self.stamps], dtype=np.float64)

    @property
    def method(self) -> str | None:
        """The method that made the completion (``'network'``, ``'ipbasic'``, ...)."""
        return self.meta.get("method")

    @property
    def source(self) -> Sequence:
        """The source sequence (opened on first use)."""
        if self._source is None:
            if self.meta.get("copied_source") and (self.path / "depth.txt").is_file():
                seq = read_layout(self.path)
            else:
                where = self.meta.get("source")
                if not where:
                    raise DataError(self.path, "the completion folder holds no copy of its source and names none")
                seq = open_sequence(where)
            self.check_matches(seq)
            self._source = seq
        return self._source

    @property
    def has_ground_truth(self) -> bool:
        return self.source.has_ground_truth

    @property
    def poses(self) -> np.ndarray:
        return self.source.poses

    def check_covers(self, sequence: Sequence) -> None:
        """Raise :class:`DataError` unless this completion covers ``sequence``: the same
        image size, and its first ``len(sequence)`` frames at the sequence's timestamps.

        A completion of a whole sequence so covers the view of its first frames
        (``sequence.first(n)``, ``--frames N``), but not a view that starts later
        (``sequence.between(a, b)``, ``--frames A:B``): its frames are served by index.
        """
        start = getattr(sequence, "start", 0)
        if start:
            raise DataError(self.path, f"a completion folder serves a sequence from its first frame, and this view "
                                       f"starts at frame {start} (--frames A:B): complete on the fly instead "
                                       "(--checkpoint or --method)")
        if sequence.intrinsics.shape != self._shape:
            h, w = sequence.intrinsics.shape
            raise DataError(self.path, f"completed images are {self._shape[1]}x{self._shape[0]} but the sequence's "
                                       f"are {w}x{h} (width x height)")
        if len(self) < len(sequence):
            raise DataError(self.path, f"holds {len(self)} completed frames but the sequence has {len(sequence)}; "
                                       "run `pdcmap complete` on the whole sequence")
        theirs = [format_timestamp(float(t)) for t in sequence.timestamps]
        ours = self.stamps[:len(theirs)]
        if theirs != ours:
            k = next(i for i, (a, b) in enumerate(zip(theirs, ours)) if a != b)
            raise DataError(self.path, f"frame {k} is completed at timestamp {ours[k]} but the sequence's "
                                       f"frame {k} is at {theirs[k]}: this completion belongs to another sequence")

    def check_matches(self, sequence: Sequence) -> None:
        """Raise :class:`DataError` unless this completion covers exactly ``sequence``
        (:meth:`check_covers`, and no more frames): what its own source must be."""
        self.check_covers(sequence)
        if len(sequence) != len(self):
            raise DataError(self.path, f"holds {len(self)} completed frames but the sequence "
                                       f"{sequence.location} has {len(sequence)}")

    def check_source(self, index: int, frame: Frame) -> None:
        """Raise :class:`DataError` unless ``frame`` has the colour and depth frame
        ``index`` was completed from (as recorded in ``frames.sha256``; folders written
        before pdcmap kept records are not checked).

        :meth:`check_matches` compares timestamps only; this catches a sequence
        regenerated or edited after its completion, frame by frame, for the cost of
        hashing the frame's images.
        """
        record = self._records.get(self.stamps[index])
        if record is None or not self._records_scale:
            return
        if inputs_digest(frame, float(self._records_scale)) != record.source.inputs:
            raise DataError(self.path, f"frame {index} (timestamp {self.stamps[index]}) of the sequence is not the "
                                       "frame this completion was made from (its colour or depth differ: the "
                                       "sequence changed since); run `pdcmap complete` on it again")

    def load_completion(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Completed depth and sigma of frame ``index`` (float32 metres, sigma inf where no depth).

        Raises
        ------
        DataError
            Missing, corrupt or wrongly sized image.
        """
        depth = read_depth_png(self._depth_paths[index], self.depth_scale, shape=self._shape)
        raw = read_uint16_png(self._sigma_paths[index], shape=self._shape, what="sigma image")
        sigma = decode_sigma(raw, self.depth_scale)
        sigma[depth <= 0] = np.inf
        return depth, sigma

    def load_lower_bound(self, index: int) -> np.ndarray | None:
        """Lower bound of frame ``index`` (float32 metres, 0 where none), or None when
        the folder holds no lower bounds.

        Raises
        ------
        DataError
            Missing, corrupt or wrongly sized image.
        """
        if self._lower_paths is None:
            return None
        return read_depth_png(self._lower_paths[index], self.depth_scale, shape=self._shape)

    def load_beyond_range(self, index: int) -> np.ndarray | None:
        """Beyond-range probability of frame ``index`` ((H, W) float32 in [0, 1]), or
        None when the folder holds none.

        Raises
        ------
        DataError
            Missing, corrupt or wrongly sized image.
        """
        if self._beyond_paths is None:
            return None
        raw = read_uint16_png(self._beyond_paths[index], shape=self._shape, what="beyond-range probability image")
        return decode_probability(raw)

    def load(self, index: int) -> Frame:
        frame = self.source[index]
        self.check_source(index, frame)  # a source named by path may have changed since
        depth, sigma = self.load_completion(index)
        frame.extras["depth_completed"] = depth
        frame.extras["sigma"] = sigma
        if self._lower_paths is not None:
            frame.extras["lower_bound"] = self.load_lower_bound(index)
        if self._beyond_paths is not None:
            frame.extras["beyond_range"] = self.load_beyond_range(index)
        return frame


def read_completion(path: str | Path, source: Sequence | None = None, **kwargs) -> CompletionSequence:
    """Open a completion folder written by ``pdcmap complete`` (see :class:`CompletionSequence`)."""
    return CompletionSequence(path, source=source, **kwargs)


def describe_completion(path: str | Path) -> dict[str, Any]:
    """What a completion folder holds, from its ``completion.yaml``: ``method``,
    ``checkpoint``, ``frames``, ``finished``, ``calibrated``, ``lower_bound_q`` (None
    when it has no lower bounds) and ``beyond_range_classifier`` (None when it has no
    beyond-range probabilities).

    Raises
    ------
    DataError
        Not a completion folder.
    """
    meta = _read_meta(Path(path))
    beyond = meta.get("beyond_range")
    return {"method": meta.get("method"), "checkpoint": meta.get("checkpoint"), "frames": int(meta["n_frames"]),
            "finished": bool(meta["complete"]), "calibrated": meta.get("calibration") is not None,
            "lower_bound_q": meta.get("lower_bound_q"),
            "beyond_range_classifier": beyond.get("classifier") if isinstance(beyond, dict) else None}


def is_completion(path: str | Path) -> bool:
    """Whether ``path`` is a completion folder (holds a ``completion.yaml`` of this format)."""
    try:
        _read_meta(Path(path))
    except DataError:
        return False
    return True
