"""Completed sequences on disk: what ``pdcmap complete`` writes and how to read it back.

A completion folder holds, for every frame of the source sequence (keyed by its depth
timestamp, written ``%.6f``):

- ``depth_completed/<ts>.png``: completed depth, uint16 = metres * depth_scale
  (0 = no value; the TUM scale 5000 unless the source's own scale is smaller, e.g.
  2000 for synthetic rooms up to 15 m, so that no range is lost);
- ``sigma/<ts>.png``: the predicted standard deviation, uint16 at the same scale
  (0 where the completed depth is 0; saturated at 65535 for sigmas beyond the range);
- ``depth_completed.txt``, ``sigma.txt``: TUM index files (``timestamp filename``);
- ``completion.yaml``: format, version, method, checkpoint, source, depth scale,
  camera, frame count and a fingerprint of the source's timestamps, and whether the
  run finished;
- unless written with ``copy_source=False``: the source frames themselves in the pdcmap
  layout (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``, ``intrinsics.txt``, ground
  truth if any, ``scene.ply`` / ``meta.yaml`` if the source has them), so that
  :func:`pdcmap.data.layout.read_layout` opens the folder as an ordinary sequence.
  Without the copy, :func:`read_completion` opens the source named in
  ``completion.yaml``.

Writing is resumable: each image is written atomically, and a frame whose two images
exist is not computed again; the index files and ``complete: true`` are written last,
so an interrupted folder is never mistaken for a finished one. :func:`read_completion`
returns a :class:`CompletionSequence` whose frames carry ``extras['depth_completed']``
and ``extras['sigma']``; a folder that is unfinished, has fewer frames than its source,
images of another resolution, or does not match the sequence it is used with is a
:class:`~pdcmap.errors.DataError` that says so.
"""

from __future__ import annotations

import hashlib
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm

from pdcmap.completion.methods import Completer, complete_many
from pdcmap.data.frame import Frame, Intrinsics, Sequence, path_name
from pdcmap.data.imageio import read_depth_png, read_uint16_png, write_depth_png, write_png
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
DEPTH_INDEX = "depth_completed.txt"
SIGMA_INDEX = "sigma.txt"
TUM_DEPTH_SCALE = 5000.0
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


class CompletionWriter:
    """Writes the completed depth and sigma of a sequence's frames, resumably.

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
    """

    _MATCH_KEYS = ("method", "checkpoint", "source", "depth_scale", "width", "height", "n_frames", "stamps_sha1")

    def __init__(self, out_dir: str | Path, stamps: list[str], intrinsics: Intrinsics,
                 depth_scale: float = TUM_DEPTH_SCALE, info: dict[str, Any] | None = None,
                 overwrite: bool = False):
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
            "complete": False,
        }
        for key in ("method", "checkpoint", "source"):
            self.meta.setdefault(key, None)
        #: The description found in ``out_dir`` when resuming (None for a fresh folder).
        self.previous: dict[str, Any] | None = None
        self._prepare(overwrite)
        (self.out_dir / DEPTH_DIR).mkdir(parents=True, exist_ok=True)
        (self.out_dir / SIGMA_DIR).mkdir(parents=True, exist_ok=True)
        _write_meta(self.out_dir, self.meta)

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
        different = [k for k in self._MATCH_KEYS if old.get(k) != self.meta.get(k)]
        if different:
            shown = ", ".join(f"{k}: {old.get(k)!r} -> {self.meta.get(k)!r}" for k in different[:3])
            raise DataError(out, f"holds a completion made differently ({shown}); use --overwrite "
                                 "(overwrite=True) to replace it, or choose another output folder")

    def _clear(self) -> None:
        # Only called on a folder holding our completion.yaml: everything of the
        # completion and of its source copy goes, other files stay.
        out = self.out_dir
        for name in (DEPTH_DIR, SIGMA_DIR, *_LAYOUT_ENTRIES):
            if (out / name).is_dir() and not (out / name).is_symlink():
                shutil.rmtree(out / name)
        for name in (DEPTH_INDEX, SIGMA_INDEX, META_FILE, *_LAYOUT_ENTRIES):
            if (out / name).is_file() or (out / name).is_symlink():
                (out / name).unlink()

    def _paths(self, index: int) -> tuple[Path, Path]:
        stamp = self.stamps[index]
        return self.out_dir / DEPTH_DIR / f"{stamp}.png", self.out_dir / SIGMA_DIR / f"{stamp}.png"

    def is_done(self, index: int) -> bool:
        """Whether frame ``index`` was written (by this run or an interrupted earlier one)."""
        depth_path, sigma_path = self._paths(index)
        return depth_path.is_file() and sigma_path.is_file()

    def n_done(self) -> int:
        """Number of frames written so far."""
        return sum(self.is_done(i) for i in range(len(self.stamps)))

    def write(self, index: int, depth: np.ndarray, sigma: np.ndarray) -> None:
        """Write frame ``index``'s completed depth and sigma (metres), each atomically."""
        depth = np.asarray(depth, dtype=np.float32)
        sigma = np.asarray(sigma, dtype=np.float32)
        if depth.shape != self.shape or sigma.shape != self.shape:
            raise ValueError(f"frame {index}: depth {depth.shape} / sigma {sigma.shape}, the camera is {self.shape}")
        depth_path, sigma_path = self._paths(index)
        # The stored depth decides where sigma is meaningful (out-of-range depth -> 0).
        stored = np.where(np.isfinite(depth) & (depth > 0) & (depth * self.depth_scale < 65535.5), depth, 0.0)
        write_png(sigma_path, encode_sigma(sigma, stored, self.depth_scale))
        write_depth_png(depth_path, stored, self.depth_scale)

    def close(self) -> None:
        """Write the index files and mark the folder complete.

        Raises
        ------
        DataError
            If some frame has not been written.
        """
        missing = [s for i, s in enumerate(self.stamps) if not self.is_done(i)]
        if missing:
            raise DataError(self.out_dir, f"{len(missing)} of {len(self.stamps)} frames are not written yet "
                                          f"(first: {missing[0]})")
        _write_index(self.out_dir / DEPTH_INDEX, "completed depth maps", DEPTH_DIR, self.stamps, self.depth_scale)
        _write_index(self.out_dir / SIGMA_INDEX, "completion standard deviation (metres * depth_scale)",
                     SIGMA_DIR, self.stamps, self.depth_scale)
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

    Returns
    -------
    CompletionSummary
    """
    if batch_size < 1:
        raise ValueError(f"batch size must be at least 1, got {batch_size}")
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
    writer = CompletionWriter(out_dir, stamps, sequence.intrinsics, completion_depth_scale(source_scale),
                              info=info, overwrite=overwrite)
    layout = None
    previous = writer.previous or {}
    if previous.get("complete") and previous.get("copied_source"):
        info["copied_source"] = writer.meta["copied_source"] = True  # the finished copy stays valid
        copy_source = False
    if copy_source:
        layout = LayoutWriter(out_dir, sequence.intrinsics, depth_scale=float(source_scale or TUM_DEPTH_SCALE),
                              overwrite=True)
    name = str(info.get("method") or type(method).__name__)
    start = time.perf_counter()
    spent = 0.0
    computed = resumed = 0
    pending: list[tuple[int, np.ndarray, np.ndarray]] = []

    def flush() -> None:
        nonlocal spent, computed
        if not pending:
            return
        t0 = time.perf_counter()
        outputs = complete_many(method, [p[1] for p in pending], [p[2] for p in pending], name)
        spent += time.perf_counter() - t0
        for (i, _, _), (depth, sigma) in zip(pending, outputs):
            writer.write(i, depth, sigma)
        computed += len(pending)
        bar.update(len(pending))
        pending.clear()

    with tqdm(total=len(stamps), desc=f"complete ({name})", unit="frame", disable=not progress) as bar:
        for i in range(len(stamps)):
            done = writer.is_done(i)
            if done and layout is None:
                resumed += 1
                bar.update(1)
                continue
            frame = sequence[i]
            if layout is not None:
                layout.write(frame)
            if done:
                resumed += 1
                bar.update(1)
                continue
            pending.append((i, frame.rgb, frame.depth))
            if len(pending) >= batch_size:
                flush()
        flush()
    if layout is not None:
        _copy_scene_files(sequence, layout)
        layout.close()
    writer.close()
    return CompletionSummary(out_dir, len(stamps), computed, resumed, time.perf_counter() - start,
                             spent / computed if computed else float("nan"))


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
        sigma_entries = read_index(self.path / SIGMA_INDEX, check_files)
        self.stamps = [e.stamp for e in depth_entries]
        if len(self.stamps) != n_expected or _fingerprint(self.stamps) != meta["stamps_sha1"]:
            raise DataError(self.path / DEPTH_INDEX, f"lists {len(self.stamps)} frames but the source sequence has "
                                                     f"{n_expected} (or other timestamps); the folder is incomplete "
                                                     "or was edited; run `pdcmap complete --overwrite`")
        if [e.stamp for e in sigma_entries] != self.stamps:
            raise DataError(self.path / SIGMA_INDEX, f"lists other frames than {DEPTH_INDEX} "
                                                     f"({len(sigma_entries)} vs {len(depth_entries)} entries)")
        self._depth_paths = [e.path for e in depth_entries]
        self._sigma_paths = [e.path for e in sigma_entries]
        try:
            fx, fy, cx, cy = (float(v) for v in meta["intrinsics"])
            self._intrinsics = Intrinsics(fx, fy, cx, cy, self._shape[1], self._shape[0])
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(self.path / META_FILE, f"bad or missing camera 'intrinsics' ({exc})") from None
        self._source = source
        if source is not None:
            self.check_matches(source)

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
        (``sequence.first(n)``, ``--frames N``).
        """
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

    def load(self, index: int) -> Frame:
        frame = self.source[index]
        depth, sigma = self.load_completion(index)
        frame.extras["depth_completed"] = depth
        frame.extras["sigma"] = sigma
        return frame


def read_completion(path: str | Path, source: Sequence | None = None, **kwargs) -> CompletionSequence:
    """Open a completion folder written by ``pdcmap complete`` (see :class:`CompletionSequence`)."""
    return CompletionSequence(path, source=source, **kwargs)


def is_completion(path: str | Path) -> bool:
    """Whether ``path`` is a completion folder (holds a ``completion.yaml`` of this format)."""
    try:
        _read_meta(Path(path))
    except DataError:
        return False
    return True
