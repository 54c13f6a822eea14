"""Checkpoints: round trip with config and metadata; clear errors for bad files."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from completion_toy import one_thread, tiny_model_config  # noqa: F401
from pdcmap.completion.checkpoint import (
    check_architecture,
    load_checkpoint,
    load_network,
    make_checkpoint,
    save_checkpoint,
)
from pdcmap.completion.networks import build_networks
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.errors import CheckpointError

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture
def model_file(tmp_path):
    cfg = tiny_model_config()
    nets = build_networks(cfg)
    path = save_checkpoint(tmp_path / "m.pt", make_checkpoint("model", cfg, nets, metadata={"note": "x"}))
    return path, cfg, nets


def test_round_trip_keeps_weights_config_and_metadata(model_file):
    path, cfg, nets = model_file
    ckpt = load_checkpoint(path)
    assert ckpt["model_config_obj"] == cfg
    assert ckpt["metadata"]["note"] == "x" and "created" in ckpt["metadata"]
    fresh = build_networks(tiny_model_config())["completion"]
    load_network(fresh, ckpt, "completion")
    for k, v in nets["completion"].state_dict().items():
        assert torch.equal(fresh.state_dict()[k], v)


def test_truncated_file(model_file, tmp_path):
    path, _, _ = model_file
    data = path.read_bytes()
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt") as info:
        load_checkpoint(bad)
    assert str(bad) in str(info.value)
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        CompletionPipeline.from_checkpoint(bad)


def test_foreign_and_missing_files(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    plain = tmp_path / "plain.pt"
    torch.save({"weight": torch.zeros(3)}, plain)
    with pytest.raises(CheckpointError, match="not a pdcmap checkpoint"):
        load_checkpoint(plain)
    text = tmp_path / "text.pt"
    text.write_text("hello")
    with pytest.raises(CheckpointError):
        load_checkpoint(text)


def test_other_architecture_is_refused(model_file):
    path, _, _ = model_file
    ckpt = load_checkpoint(path)
    wider = tiny_model_config(width=12)
    with pytest.raises(CheckpointError, match="another architecture.*width"):
        check_architecture(ckpt, wider)
    with pytest.raises(CheckpointError, match="another architecture"):
        load_network(build_networks(wider)["completion"], ckpt, "completion")
    shared = tiny_model_config(variant="shared_decoder")
    with pytest.raises(CheckpointError, match="another architecture"):
        load_network(build_networks(shared)["completion"], ckpt, "completion")
    # A model checkpoint cannot be resumed.
    with pytest.raises(CheckpointError, match="cannot be resumed"):
        load_checkpoint(path, kind="training")


def test_pipeline_loads_its_model(model_file):
    path, cfg, _ = model_file
    pipe = CompletionPipeline.from_checkpoint(path)
    assert pipe.config == cfg and pipe.metadata["note"] == "x"


def test_missing_default_model_is_a_clear_error(monkeypatch, tmp_path):
    import pdcmap.completion.pipeline as pipeline

    monkeypatch.setattr(pipeline, "DEFAULT_MODEL", tmp_path / "default.pt")
    with pytest.raises(CheckpointError, match="default model is missing"):
        CompletionPipeline.from_checkpoint(None)


def _flip_middle(data: bytes, n: int = 64) -> bytes:
    middle = len(data) // 2
    return data[:middle] + bytes(b ^ 0xFF for b in data[middle:middle + n]) + data[middle + n:]


def test_flipped_bytes_are_detected(model_file, tmp_path):
    # torch.load does not check the zip CRCs: without a check these weights load silently.
    path, _, _ = model_file
    bad = tmp_path / "flipped.pt"
    bad.write_bytes(_flip_middle(path.read_bytes()))
    with pytest.raises(CheckpointError, match="corrupt.*CRC") as info:
        load_checkpoint(bad)
    assert str(bad) in str(info.value)
    with pytest.raises(CheckpointError, match="corrupt"):
        CompletionPipeline.from_checkpoint(bad)


def test_flipped_shipped_model_is_detected(tmp_path):
    # The case of issue 14: 64 bytes flipped in the middle of the shipped model.
    from pdcmap.completion.pipeline import DEFAULT_MODEL

    bad = tmp_path / "flipped.pt"
    bad.write_bytes(_flip_middle(DEFAULT_MODEL.read_bytes()))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(bad)


def test_not_a_zip_file(tmp_path):
    text = tmp_path / "text.pt"
    text.write_bytes(b"\x80\x02}q\x00." + b"not a zip" * 10)
    with pytest.raises(CheckpointError, match="not a zip archive") as info:
        load_checkpoint(text)
    assert str(text) in str(info.value)


def test_depth_slopes_model_round_trip_and_refusal(tmp_path):
    """A model whose normal network sees the depth slopes loads as one, completes, and is
    refused where a plain normal network is expected (and the other way round)."""
    cfg = tiny_model_config(normals_depth_slopes=True)
    torch.manual_seed(0)
    nets = build_networks(cfg)
    path = save_checkpoint(tmp_path / "slopes.pt", make_checkpoint("model", cfg, nets))
    pipe = CompletionPipeline.from_checkpoint(path)
    assert pipe.config.normals_depth_slopes
    depth = np.full((48, 64), 2.0, np.float32)
    depth[:, :20] = 0
    completed, sigma = pipe.complete(np.full((48, 64, 3), 128, np.uint8), depth)
    assert completed.shape == (48, 64) and np.isfinite(completed).all() and (sigma > 0).all()
    ckpt = load_checkpoint(path)
    with pytest.raises(CheckpointError, match="normals_depth_slopes"):
        check_architecture(ckpt, tiny_model_config())
    with pytest.raises(CheckpointError, match="another architecture"):
        load_network(build_networks(tiny_model_config())["normals"], ckpt, "normals")
