"""Fuzzing the readers: every broken input is a DataError naming a file, never another exception.

For each reader (TUM, pdcmap layout, InteriorNet, Matterport, ROS 1 bag) a tiny valid
sequence is written once; then, case by case, a copy has one of its files broken --
truncated, bits flipped, replaced by garbage, or an image re-encoded with the wrong
dtype, channel count or size -- and the copy is opened and every frame read. Reading
may succeed (a flipped bit in a pixel is still an image), but any failure must be a
:class:`~pdcmap.errors.DataError` whose path is in the sequence. The cases are drawn
from NumPy generators with fixed seeds, so every run breaks the same files the same way.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pytest

from _readers_helpers import write_tum_folder
from pdcmap.data.imageio import DataWarning
from pdcmap.data.layout import write_layout
from pdcmap.data.open import open_sequence
from pdcmap.errors import DataError

CASES_PER_READER = 30


# ----------------------------------------------------------------------- the sequences
def tum(root: Path) -> Path:
    return write_tum_folder(root, n=3, width=32, height=24)["root"]


def layout(root: Path) -> Path:
    from test_layout import K, make_frames  # frames with every ground-truth image

    write_layout(root, make_frames(2), K, depth_scale=1000.0)
    return root


def interiornet(root: Path) -> Path:
    from test_interiornet import write_scene

    write_scene(root)
    return root


def matterport(root: Path) -> Path:
    from test_matterport import write_house

    write_house(root)
    return root


def ros1_bag(root: Path) -> Path:
    pytest.importorskip("rosbags")
    from test_rosbag import write_ros1_bag

    root.mkdir(parents=True)
    write_ros1_bag(root / "rgbd.bag", n=2)
    return root / "rgbd.bag"


READERS: dict[str, Callable[[Path], Path]] = {
    "tum": tum, "layout": layout, "interiornet": interiornet, "matterport": matterport, "rosbag": ros1_bag}


# ----------------------------------------------------------------------- the breakages
def truncate(data: bytes, rng: np.random.Generator) -> bytes:
    return data[: int(rng.integers(0, max(len(data), 1)))]


def flip_bits(data: bytes, rng: np.random.Generator) -> bytes:
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 9))):
        i = int(rng.integers(0, len(out)))
        out[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(out)


def garbage(data: bytes, rng: np.random.Generator) -> bytes:
    kind = int(rng.integers(0, 3))
    if kind == 0:  # random bytes
        return rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes()
    if kind == 1:  # text of the right shape but nonsense fields
        words = ["nan", "inf", "-1", "0", "1e400", "x", "#", "depth/none.png", "1.0.0", ""]
        lines = [" ".join(rng.choice(words, int(rng.integers(1, 9)))) for _ in range(int(rng.integers(1, 6)))]
        return "\n".join(lines).encode()
    return b""  # an empty file


def _reencoded(path: Path, convert: Callable[[np.ndarray], np.ndarray]) -> bytes:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    ok, buffer = cv2.imencode(".png", convert(image))
    assert ok
    return buffer.tobytes()


def wrong_dtype(path: Path, rng: np.random.Generator) -> bytes:
    """8-bit where 16-bit is stored, 16-bit where 8-bit is."""
    def convert(image):
        if image.dtype == np.uint16:
            return (image >> 8).astype(np.uint8)
        return image.astype(np.uint16) * 257

    return _reencoded(path, convert)


def wrong_channels(path: Path, rng: np.random.Generator) -> bytes:
    """RGBA for colour, colour for single-channel images, grey for colour."""
    def convert(image):
        if image.ndim == 2:
            return np.repeat(image[:, :, None], 3, axis=2)
        if rng.integers(0, 2):
            return np.concatenate([image, np.full(image.shape[:2] + (1,), 255, image.dtype)], axis=2)
        return np.ascontiguousarray(image[:, :, 0])

    return _reencoded(path, convert)


def wrong_size(path: Path, rng: np.random.Generator) -> bytes:
    def convert(image):
        h, w = image.shape[:2]
        size = (max(1, w + int(rng.choice([-7, -1, 1, 9]))), max(1, h + int(rng.choice([-5, -1, 1, 3]))))
        return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST)

    return _reencoded(path, convert)


BYTE_BREAKAGES = {"truncate": truncate, "flip_bits": flip_bits, "garbage": garbage}
IMAGE_BREAKAGES = {"wrong_dtype": wrong_dtype, "wrong_channels": wrong_channels, "wrong_size": wrong_size}


def break_one_file(root: Path, rng: np.random.Generator) -> tuple[Path, str]:
    """Break one file of the sequence at ``root`` (a folder or a bag file) in place."""
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
    # Half the cases break a file other than an image (index, poses, intrinsics, ...):
    # there are few of them, but each is parsed by hand.
    others = [p for p in files if p.suffix != ".png"]
    pool = others if others and rng.integers(0, 2) else files
    victim = pool[int(rng.integers(0, len(pool)))]
    names = list(BYTE_BREAKAGES) + (list(IMAGE_BREAKAGES) if victim.suffix == ".png" else [])
    how = names[int(rng.integers(0, len(names)))]
    if how in BYTE_BREAKAGES:
        victim.write_bytes(BYTE_BREAKAGES[how](victim.read_bytes(), rng))
    else:
        victim.write_bytes(IMAGE_BREAKAGES[how](victim, rng))
    return victim, how


def read_everything(path: Path) -> None:
    seq = open_sequence(path)
    try:
        for i in range(len(seq)):
            seq[i]
    finally:
        close = getattr(seq, "close", None)
        if close is not None:
            close()


# ----------------------------------------------------------------------- the test
@pytest.mark.parametrize("reader", list(READERS))
def test_broken_files_are_data_errors_naming_a_file_of_the_sequence(reader, tmp_path):
    pristine = READERS[reader](tmp_path / "pristine" / "seq")
    read_everything(pristine)  # the unbroken sequence reads
    rng = np.random.default_rng(1400 + list(READERS).index(reader))
    outcomes, wrong = {"read": 0, "DataError": 0}, []
    for case in range(CASES_PER_READER):
        copy_root = tmp_path / f"case{case}"
        shutil.copytree(pristine.parent, copy_root)
        seq = copy_root / pristine.name
        victim, how = break_one_file(seq, rng)
        what = f"case {case}: {how} {victim.relative_to(copy_root)}"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DataWarning)  # skipped frames, implausible depth scale
            try:
                read_everything(seq)
                outcomes["read"] += 1
            except DataError as exc:
                outcomes["DataError"] += 1
                named = exc.path
                if named is None or not (named == seq or seq in named.parents):
                    wrong.append(f"{what}: the error names no file of the sequence: {exc}")
            except Exception as exc:  # noqa: BLE001 - what the test is looking for
                wrong.append(f"{what}: {type(exc).__name__}: {exc}")
        shutil.rmtree(copy_root)
    assert not wrong, "\n".join(wrong)
    assert outcomes["DataError"] >= CASES_PER_READER // 3, outcomes  # the breakages do break things
