"""Training data: samples, crops and flips, deterministic batches, split by scene seed."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from completion_toy import one_thread, toy_frame, toy_sequence  # noqa: F401
from pdcmap.completion.dataset import (
    CompletionDataset,
    EpochBatches,
    SampleKey,
    find_sequences,
    make_dataset,
    split_folders,
    split_plan,
)
from pdcmap.completion.inputs import (
    aux_input,
    completion_input,
    depth_to_tensor,
    pad_to,
    padded_size,
    rgb_to_tensor,
    scaled_size,
)
from pdcmap.completion.loss import IGNORE_LABEL
from pdcmap.data.frame import InMemorySequence
from pdcmap.errors import DataError

pytestmark = pytest.mark.usefixtures("one_thread")


def test_input_tensors_and_channels():
    f = toy_frame(1)
    rgb = rgb_to_tensor(f.rgb)
    depth_np = f.depth.copy()
    depth_np[0, :3] = [np.nan, -1.0, np.inf]
    depth = depth_to_tensor(depth_np)
    assert rgb.shape == (1, 3, 48, 64) and rgb.max() <= 1.0
    assert depth.shape == (1, 1, 48, 64) and torch.all(depth[0, 0, 0, :3] == 0)
    x = aux_input(rgb, depth, 10.0)
    assert torch.equal(x[:, 4] > 0, depth[:, 0] > 0)
    torch.testing.assert_close(x[:, 3], depth[:, 0] / 10.0)
    full = completion_input(rgb, depth, torch.zeros(1, 3, 48, 64), torch.zeros(1, 2, 48, 64), 10.0)
    assert full.shape == (1, 10, 48, 64)
    assert scaled_size(480, 640, 320) == (240, 320)
    assert padded_size(250, 330, 16) == (256, 336)
    assert pad_to(torch.ones(1, 1, 3, 5), (4, 8)).shape == (1, 1, 4, 8)
    with pytest.raises(ValueError):
        rgb_to_tensor(np.zeros((4, 4)))


def test_sample_fields_and_padding():
    ds = CompletionDataset([toy_sequence(3)], image_width=64, size=(64, 64))
    s = ds[0]
    assert s["rgb"].shape == (3, 64, 64) and s["depth_gt"].shape == (1, 64, 64)
    assert s["boundary_gt"].dtype == torch.int64
    # Frames are 48 high: 16 padded rows are invalid everywhere.
    assert torch.all(s["depth_gt"][:, 48:] == 0) and torch.all(s["depth"][:, 48:] == 0)
    assert torch.all(s["boundary_gt"][48:] == IGNORE_LABEL) and not s["region"][:, 48:].any()
    assert torch.all(s["normals_gt"][:, 48:] == 0)
    full = CompletionDataset([toy_sequence(2)], image_width=64, size=None)[1]
    assert full["rgb"].shape == (3, 48, 64)
    # Scaled to the model width.
    half = CompletionDataset([toy_sequence(1)], image_width=32, size=None)[0]
    assert half["depth"].shape == (1, 32, 32)  # 24 rows padded to 32


def test_augmentation_is_a_function_of_the_key():
    ds = CompletionDataset([toy_sequence(4)], image_width=64, size=(32, 48), augment=True)
    a = ds[SampleKey(2, (0, 0, 1))]
    b = ds[SampleKey(2, (0, 0, 1))]
    assert all(torch.equal(a[k], b[k]) for k in a)
    outs = [ds[SampleKey(2, (0, 0, e))]["depth_gt"] for e in range(8)]
    assert len({o.numpy().tobytes() for o in outs}) > 1


def test_flip_negates_normal_x():
    seq = toy_sequence(1)
    ds = CompletionDataset([seq], image_width=64, size=(48, 64), augment=True)
    ref = CompletionDataset([seq], image_width=64, size=(48, 64))[0]
    for e in range(20):
        s = ds[SampleKey(0, (0, 0, e))]
        if torch.equal(s["depth_gt"], ref["depth_gt"].flip(-1)):
            torch.testing.assert_close(s["normals_gt"][0], -ref["normals_gt"][0].flip(-1))
            torch.testing.assert_close(s["normals_gt"][1:], ref["normals_gt"][1:].flip(-1))
            return
    pytest.fail("no flipped sample in 20 draws")


def test_epoch_batches_are_deterministic_disjoint_and_resumable():
    n, b = 23, 3
    a = [[k.index for k in batch] for batch in EpochBatches(n, b, seed=1, stage=0, epoch=2, size=None)]
    again = [[k.index for k in batch] for batch in EpochBatches(n, b, seed=1, stage=0, epoch=2, size=None)]
    assert a == again and len(a) == n // b
    other = [[k.index for k in batch] for batch in EpochBatches(n, b, seed=1, stage=0, epoch=3, size=None)]
    assert a != other
    resumed = [[k.index for k in batch] for batch in EpochBatches(n, b, 1, 0, 2, None, start=4)]
    assert resumed == a[4:]
    r0 = [k.index for batch in EpochBatches(n, b, 1, 0, 2, None, rank=0, world=2) for k in batch]
    r1 = [k.index for batch in EpochBatches(n, b, 1, 0, 2, None, rank=1, world=2) for k in batch]
    assert not set(r0) & set(r1) and len(r0) == len(r1) == (n // (2 * b)) * b


def test_missing_ground_truth_is_a_data_error():
    f = toy_frame(0)
    f.depth_gt = None
    ds = CompletionDataset([InMemorySequence([f])], image_width=64, size=(48, 64))
    with pytest.raises(DataError, match="ground-truth"):
        ds[0]


def test_split_plan_never_shares_scene_seeds():
    plan = split_plan(10, 3, 4, seed=7, families=["a", "b", "c"])
    seeds = {s: {sd for _, sd in scenes} for s, scenes in plan.items()}
    assert len(seeds["train"]) == 10 and len(seeds["val"]) == 3 and len(seeds["test"]) == 4
    assert not seeds["train"] & seeds["val"] and not seeds["train"] & seeds["test"]
    assert not seeds["val"] & seeds["test"]
    assert {f for f, _ in plan["train"]} == {"a", "b", "c"}
    # More training scenes keep the same validation / test scenes.
    assert split_plan(20, 3, 4, seed=7, families=["a", "b", "c"])["test"] == plan["test"]


def test_make_dataset_writes_readable_splits(tmp_path):
    out = make_dataset(tmp_path / "ds", 1, 1, 1, frames_per_scene=2, size=(32, 24), seed=3,
                       families=["office"], progress=False)
    for split in ("train", "val", "test"):
        (seq,) = split_folders(out, split)
        assert (seq / ".complete").is_file()
    ds = CompletionDataset(out / "train", image_width=32, size=(32, 32))
    assert len(ds) == 2
    s = ds[0]
    assert s["depth_gt"].shape == (1, 32, 32) and s["depth_gt"].max() > 0
    assert (out / "dataset.yaml").is_file()
    # Re-running keeps finished sequences (resumable) and is cheap.
    mtime = (split_folders(out, "test")[0] / "depth.txt").stat().st_mtime_ns
    make_dataset(tmp_path / "ds", 1, 1, 1, frames_per_scene=2, size=(32, 24), seed=3,
                 families=["office"], progress=False)
    assert (split_folders(out, "test")[0] / "depth.txt").stat().st_mtime_ns == mtime
    with pytest.raises(DataError):
        find_sequences(tmp_path / "nowhere")
