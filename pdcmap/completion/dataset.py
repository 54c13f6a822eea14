"""Training data: a torch Dataset over RGB-D sequences with ground truth, and the
generator of a synthetic train / val / test set split by scene seed.

Samples are dictionaries of tensors at a fixed crop size (frames are scaled to the
model width first; random crops and horizontal flips when augmenting, padding with
invalid pixels where a frame is smaller):

=============  ===================  ==============================================
rgb            (3, H, W) float32    in [0, 1]
depth          (1, H, W) float32    raw depth, metres (0 = invalid)
depth_gt       (1, H, W) float32    ground truth, metres (0 = none / padding)
normals_gt     (3, H, W) float32    unit normals ((0, 0, 0) = none / padding)
boundary_gt    (H, W) int64         0 / 1 / 2, :data:`~pdcmap.completion.loss.IGNORE_LABEL`
                                    where unknown or padded
region         (1, H, W) bool       pixels inside the frame (not padding)
=============  ===================  ==============================================

Randomness comes from the item itself: the sampler hands the dataset ``(index, key,
size)`` with ``key`` a tuple of integers (seed, stage, epoch) and the sample's crop and
flip are drawn from ``numpy.random.default_rng((*key, index))``, so results do not
depend on worker processes or on where a run was resumed.
"""

from __future__ import annotations

import dataclasses
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Iterator, Sequence as TypingSequence

import numpy as np
import torch
import yaml
from tqdm.auto import tqdm

from pdcmap.completion.inputs import (
    depth_to_tensor,
    pad_to,
    padded_size,
    resize_nearest,
    resize_rgb,
    rgb_to_tensor,
    scaled_size,
)
from pdcmap.completion.loss import IGNORE_LABEL
from pdcmap.data.frame import Frame, Sequence
from pdcmap.data.open import open_sequence
from pdcmap.data.scenes import SCENE_FAMILIES
from pdcmap.data.synth import SynthConfig, write_synthetic_sequence
from pdcmap.errors import DataError
from pdcmap.io_utils import atomic_write_text, read_optional_yaml_dict

SPLITS = ("train", "val", "test")
DATASET_INDEX = "dataset.yaml"
DONE_MARKER = ".complete"  # written into a sequence folder once it is fully generated


def open_folder(path: str | Path) -> Sequence:
    """Open one sequence folder (any format :func:`pdcmap.data.open.open_sequence` reads)."""
    return open_sequence(path)


def _is_sequence_folder(path: Path) -> bool:
    return (path / "depth.txt").is_file() and (path / "rgb.txt").is_file()


def find_sequences(paths: str | Path | TypingSequence[str | Path]) -> list[Path]:
    """Sequence folders among ``paths``: each path is a sequence folder or a folder of
    them (searched one level down, sorted by name).

    Raises
    ------
    DataError
        A path does not exist or holds no sequence.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise DataError(p, "data folder does not exist")
        if _is_sequence_folder(p):
            found.append(p)
            continue
        subs = sorted(q for q in p.iterdir()
                      if q.is_dir() and not q.name.startswith(".") and _is_sequence_folder(q))
        if not subs:
            raise DataError(p, "holds no RGB-D sequence (no depth.txt / rgb.txt here or one level down)")
        found.extend(subs)
    return found


def split_folders(root: str | Path, split: str) -> list[Path]:
    """Sequence folders of ``split`` in a :func:`make_dataset` folder."""
    root = Path(root)
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return find_sequences(root / split)


def _spread(n: int, k: int) -> np.ndarray:
    """``k`` indices spread evenly over ``range(n)`` (all when ``k`` is 0 or >= n)."""
    if k <= 0 or k >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, k).round().astype(np.int64))


@dataclass(frozen=True)
class SampleKey:
    """What the sampler passes per item: frame index, RNG key and crop size (h, w)."""

    index: int
    key: tuple[int, ...] = ()
    size: tuple[int, int] | None = None


class CompletionDataset(torch.utils.data.Dataset):
    """Frames with ground truth from sequences, as fixed-size training samples.

    Parameters
    ----------
    sources : list of Sequence or path
        Sequences, or folders (see :func:`find_sequences`).
    image_width : int
        Frames are scaled to this width (aspect kept) before cropping.
    size : (int, int) or None
        Default sample size ``(H, W)``; None = the scaled frame padded to ``multiple``.
    augment : bool
        Random crop position and horizontal flip (else a centred crop, no flip).
    max_frames : int
        Use at most this many frames, spread evenly over the sources (0 = all).
    multiple : int
        Padding multiple when ``size`` is None.
    require_gt : bool
        Raise :class:`DataError` for frames without ``depth_gt``.
    """

    def __init__(self, sources: TypingSequence[Sequence | str | Path] | str | Path,
                 image_width: int = 320, size: tuple[int, int] | None = (256, 320),
                 augment: bool = False, max_frames: int = 0, multiple: int = 16,
                 require_gt: bool = True):
        if isinstance(sources, (str, Path)):
            sources = [sources]
        seqs: list[Sequence] = []
        for src in sources:
            if isinstance(src, Sequence):
                seqs.append(src)
            else:
                seqs.extend(open_folder(p) for p in find_sequences(src))
        if not seqs:
            raise DataError(None, "no sequences given to the completion dataset")
        self.sequences = seqs
        items = [(s, i) for s, seq in enumerate(seqs) for i in range(len(seq))]
        self.items = [items[j] for j in _spread(len(items), max_frames)]
        self.image_width = int(image_width)
        self.size = None if size is None else (int(size[0]), int(size[1]))
        self.augment = augment
        self.multiple = multiple
        self.require_gt = require_gt

    def __len__(self) -> int:
        return len(self.items)

    def frame(self, i: int) -> Frame:
        """The raw frame behind item ``i``."""
        s, j = self.items[i]
        return self.sequences[s][j]

    def describe(self) -> str:
        """Short description (sequences and frames) for logs."""
        return f"{len(self.items)} frames from {len(self.sequences)} sequences"

    def sample_tensors(self, index: int, frame: Frame) -> dict[str, torch.Tensor]:
        """Item ``index``'s tensors before cropping (:func:`frame_tensors` of its frame);
        subclasses add channels here, and they are cropped and flipped with the rest."""
        return frame_tensors(frame, self.image_width)

    def __getitem__(self, item: int | SampleKey) -> dict[str, torch.Tensor]:
        if not isinstance(item, SampleKey):
            item = SampleKey(int(item))
        frame = self.frame(item.index)
        if self.require_gt and frame.depth_gt is None:
            seq = self.sequences[self.items[item.index][0]]
            raise DataError(seq.location,
                            f"frame {self.items[item.index][1]} has no ground-truth depth (depth_gt); "
                            "training needs sequences with ground truth")
        sample = self.sample_tensors(item.index, frame)
        size = item.size or self.size
        if size is None:
            size = padded_size(*sample["rgb"].shape[-2:], self.multiple)
        rng = np.random.default_rng([*item.key, item.index]) if self.augment else None
        return crop_sample(sample, size, rng)


def frame_tensors(frame: Frame, image_width: int) -> dict[str, torch.Tensor]:
    """A frame's images as tensors scaled to ``image_width`` wide (see module doc)."""
    h, w = frame.depth.shape
    size = scaled_size(h, w, image_width)
    rgb = resize_rgb(rgb_to_tensor(frame.rgb), size)[0]
    depth = resize_nearest(depth_to_tensor(frame.depth), size)[0]
    gt = frame.depth_gt if frame.depth_gt is not None else np.zeros((h, w), np.float32)
    depth_gt = resize_nearest(depth_to_tensor(gt), size)[0]
    if frame.normals_gt is not None:
        n = torch.as_tensor(np.nan_to_num(np.asarray(frame.normals_gt, np.float32))).permute(2, 0, 1)[None]
        normals = resize_nearest(n, size)[0]
    else:
        normals = torch.zeros(3, *size)
    if frame.boundary_gt is not None:
        b = torch.as_tensor(np.asarray(frame.boundary_gt, np.int64))[None, None]
        boundary = resize_nearest(b, size)[0, 0]
    else:
        boundary = torch.full(size, IGNORE_LABEL, dtype=torch.int64)
    return {"rgb": rgb.clamp(0, 1), "depth": depth, "depth_gt": depth_gt, "normals_gt": normals,
            "boundary_gt": boundary, "region": torch.ones(1, *size, dtype=torch.bool)}


def crop_sample(sample: dict[str, torch.Tensor], size: tuple[int, int],
                rng: np.random.Generator | None = None) -> dict[str, torch.Tensor]:
    """Crop (randomly with ``rng``, else centred) and pad a sample to ``size``; with
    ``rng`` also flip it horizontally with probability 1/2 (normals' x negated)."""
    h, w = sample["rgb"].shape[-2:]
    th, tw = size
    if rng is not None:
        top = int(rng.integers(0, h - th + 1)) if h > th else 0
        left = int(rng.integers(0, w - tw + 1)) if w > tw else 0
        flip = bool(rng.random() < 0.5)
    else:
        top, left, flip = max(0, (h - th) // 2), max(0, (w - tw) // 2), False
    out = {}
    for name, t in sample.items():
        t = t[..., top:top + th, left:left + tw]
        if flip:
            t = t.flip(-1)
            if name == "normals_gt":
                t = t * torch.tensor([-1.0, 1.0, 1.0]).view(3, 1, 1)
        fill = IGNORE_LABEL if name == "boundary_gt" else 0
        out[name] = pad_to(t, size, value=fill).contiguous()
    return out


class EpochBatches:
    """Deterministic, resumable batches of one epoch for one process.

    The epoch's permutation comes from ``default_rng([seed, stage, epoch])``; step k of
    process ``rank`` takes ``perm[(k * world + rank) * B : ... + B]`` (incomplete last
    batches dropped so every process runs the same number of steps).

    Parameters
    ----------
    n_items, batch_size : int
    seed, stage, epoch : int
    size : (int, int)
        Crop size passed with every item.
    rank, world : int
    start : int
        First step to yield (resuming inside an epoch).
    """

    def __init__(self, n_items: int, batch_size: int, seed: int, stage: int, epoch: int,
                 size: tuple[int, int] | None, rank: int = 0, world: int = 1, start: int = 0):
        self.perm = np.random.default_rng([seed, stage, epoch]).permutation(n_items)
        self.batch_size = batch_size
        self.key = (seed, stage, epoch)
        self.size = None if size is None else tuple(size)
        self.rank, self.world = rank, world
        self.start = start

    @staticmethod
    def steps(n_items: int, batch_size: int, world: int = 1) -> int:
        """Steps per epoch."""
        return n_items // (batch_size * world)

    def __len__(self) -> int:
        return max(0, self.steps(len(self.perm), self.batch_size, self.world) - self.start)

    def __iter__(self) -> Iterator[list[SampleKey]]:
        b = self.batch_size
        for k in range(self.start, self.steps(len(self.perm), b, self.world)):
            lo = (k * self.world + self.rank) * b
            yield [SampleKey(int(i), self.key, self.size) for i in self.perm[lo:lo + b]]


# --- synthetic data set ---------------------------------------------------------------

SPLIT_SEED_OFFSET = {"train": 0, "val": 1_000_000, "test": 2_000_000}


def split_plan(n_train_scenes: int, n_val: int, n_test: int, seed: int = 0,
               families: TypingSequence[str] | None = None) -> dict[str, list[tuple[str, int]]]:
    """Scenes ``(family, scene_seed)`` per split; splits never share a scene seed.

    Scene seeds are ``seed + offset + i`` with offsets 0 / 1e6 / 2e6 for train / val /
    test; families cycle through ``families`` (default: all scene families).
    """
    if families is None:
        families = SCENE_FAMILIES
    families = list(families)
    if not families:
        raise ValueError("no scene families")
    counts = {"train": n_train_scenes, "val": n_val, "test": n_test}
    plan = {}
    for split, n in counts.items():
        if n < 0:
            raise ValueError(f"number of {split} scenes must be >= 0, got {n}")
        base = seed + SPLIT_SEED_OFFSET[split]
        plan[split] = [(families[i % len(families)], base + i) for i in range(n)]
    return plan


def _write_one(out_dir: str, split: str, family: str, scene_seed: int, n_frames: int, cfg) -> str:
    """Generate one sequence into a temporary folder, then rename it into place."""
    final = Path(out_dir) / split / f"{family}_{scene_seed:07d}"
    tmp = final.with_name(f".{final.name}.partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    if final.exists():
        shutil.rmtree(final)
    write_synthetic_sequence(tmp, family, scene_seed, n_frames, cfg, progress=False)
    (tmp / DONE_MARKER).write_text("complete\n")
    tmp.rename(final)
    return final.name


def make_dataset(out_dir: str | Path, n_train_scenes: int, n_val: int, n_test: int,
                 frames_per_scene: int, size: tuple[int, int] = (320, 240), seed: int = 0,
                 families: TypingSequence[str] | None = None, synth_config=None,
                 progress: bool = True, workers: int = 1) -> Path:
    """Generate a synthetic train / val / test set (split by scene seed) with
    :func:`pdcmap.data.synth.write_synthetic_sequence`.

    Layout: ``out_dir/{train,val,test}/<family>_<seed>/`` (pdcmap layout folders) and
    ``out_dir/dataset.yaml`` (the plan and settings). Resumable: sequences already
    complete are kept; an interrupted one is regenerated (each is written to a
    temporary folder and renamed when done).

    Parameters
    ----------
    out_dir : str or Path
    n_train_scenes, n_val, n_test : int
        Scenes per split (one sequence per scene).
    frames_per_scene : int
    size : (int, int)
        Image ``(width, height)`` in pixels.
    seed : int
        Base scene seed.
    families : list of str, optional
        Scene families to cycle through (default all).
    synth_config : SynthConfig, optional
        Generator settings (its width / height are replaced by ``size``).
    progress : bool
    workers : int
        Sequences generated in parallel (separate processes).

    Returns
    -------
    Path
        ``out_dir``.
    """
    if frames_per_scene < 1:
        raise ValueError(f"frames_per_scene must be >= 1, got {frames_per_scene}")
    width, height = int(size[0]), int(size[1])
    cfg = synth_config or SynthConfig()
    cfg = dataclasses.replace(cfg, width=width, height=height)
    plan = split_plan(n_train_scenes, n_val, n_test, seed, families)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    index = {
        "generator": "pdcmap.data.synth.write_synthetic_sequence",
        "seed": seed,
        "size": [width, height],
        "frames_per_scene": frames_per_scene,
        "splits": {s: [{"name": f"{f}_{sd:07d}", "family": f, "seed": sd} for f, sd in scenes]
                   for s, scenes in plan.items()},
    }
    jobs = [(s, f, sd) for s, scenes in plan.items() for f, sd in scenes
            if not (out_dir / s / f"{f}_{sd:07d}" / DONE_MARKER).is_file()]
    bar = tqdm(total=len(jobs), desc="make-dataset", unit="seq", disable=not progress)
    if workers <= 1:
        for split, family, scene_seed in jobs:
            bar.set_postfix_str(f"{split}/{family}_{scene_seed:07d}")
            _write_one(str(out_dir), split, family, scene_seed, frames_per_scene, cfg)
            bar.update(1)
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(_write_one, str(out_dir), s, f, sd, frames_per_scene, cfg)
                       for s, f, sd in jobs]
            for fut in futures:
                bar.set_postfix_str(fut.result())
                bar.update(1)
    bar.close()
    atomic_write_text(out_dir / DATASET_INDEX, yaml.safe_dump(index, sort_keys=False))
    return out_dir



def dataset_summary(root: str | Path) -> dict:
    """Contents of a data set's ``dataset.yaml`` (empty dict if absent)."""
    return read_optional_yaml_dict(Path(root) / DATASET_INDEX)


__all__ = [
    "CompletionDataset",
    "EpochBatches",
    "SampleKey",
    "crop_sample",
    "dataset_summary",
    "find_sequences",
    "frame_tensors",
    "make_dataset",
    "split_folders",
    "split_plan",
]
