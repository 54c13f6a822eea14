"""Checkpoints: weights plus the configuration and metadata that built them.

A checkpoint is a ``torch.save`` dictionary (loadable with ``weights_only=True``)::

    format        "pdcmap-checkpoint"
    version       1
    kind          "model" (networks only, what the pipeline loads) or "training"
                  (also optimiser, scheduler, progress and RNG states; resumable)
    model_config  ModelConfig as a dict;  architecture  its shape-defining fields
    networks      {"normals", "boundaries", "completion", "bc"}: state dicts
    metadata      free-form (creation time, versions, training summary, metrics)
    train_config  (training) the TrainConfig as a dict
    state         (training) progress, optimiser, scheduler, RNG, best-epoch records

Files are written atomically. ``torch.save`` writes a zip archive whose members carry
CRC-32 checksums, but ``torch.load`` does not check them: a file with flipped bytes
loads silently with wrong weights. :func:`load_checkpoint` therefore checks every
member's CRC first (:func:`check_archive`). Reading a truncated, corrupt or foreign
file, or loading weights into a network of another architecture, raises
:class:`pdcmap.errors.CheckpointError` naming the file and the problem.
"""

from __future__ import annotations

import datetime
import io
import zipfile
from pathlib import Path
from typing import Any

import torch
from torch import nn

from pdcmap import __version__
from pdcmap.completion.config import ModelConfig, model_config_from_dict
from pdcmap.config import to_dict
from pdcmap.errors import CheckpointError, ConfigError
from pdcmap.io_utils import atomic_open

FORMAT = "pdcmap-checkpoint"
VERSION = 1
KINDS = ("model", "training")
NETWORK_NAMES = ("normals", "boundaries", "completion", "bc")


def base_metadata() -> dict[str, Any]:
    """Creation time and library versions."""
    return {
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "pdcmap_version": __version__,
        "torch_version": str(torch.__version__),
    }


def plain(value: Any) -> Any:
    """``value`` in types ``torch.load(weights_only=True)`` accepts (dict, list, str,
    numbers, bool, None, tensors); anything else becomes its string form."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (bool, int, float, str, type(None), torch.Tensor)):
        return value
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:  # numpy scalars
        return value.item()
    return str(value)


def make_checkpoint(kind: str, model_config: ModelConfig, networks: dict[str, nn.Module | dict],
                    metadata: dict | None = None, train_config: dict | None = None,
                    state: dict | None = None) -> dict[str, Any]:
    """Assemble a checkpoint dictionary (state dicts are copied to CPU)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    nets = {}
    for name, net in networks.items():
        sd = net.state_dict() if isinstance(net, nn.Module) else net
        nets[name] = {k: v.detach().to("cpu", copy=True) for k, v in sd.items()}
    ckpt = {
        "format": FORMAT,
        "version": VERSION,
        "kind": kind,
        "model_config": to_dict(model_config),
        "architecture": model_config.architecture(),
        "networks": nets,
        "metadata": plain({**base_metadata(), **(metadata or {})}),
    }
    if train_config is not None:
        ckpt["train_config"] = plain(train_config)
    if state is not None:
        ckpt["state"] = state
    return ckpt


def save_checkpoint(path: str | Path, checkpoint: dict[str, Any]) -> Path:
    """Write ``checkpoint`` to ``path`` atomically (a kill never leaves half a file)."""
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(checkpoint, buffer)
    with atomic_open(path, "wb") as handle:
        handle.write(buffer.getbuffer())
    return path


def check_archive(path: str | Path) -> None:
    """Raise :class:`CheckpointError` unless ``path`` is a zip archive whose members all
    match their CRC-32 checksums.

    ``torch.load`` reads the members without checking their checksums, so this is what
    catches a checkpoint damaged on disk or in a copy. Reading the whole file once costs
    about a millisecond per megabyte.
    """
    path = Path(path)
    try:
        if not zipfile.is_zipfile(path):
            raise CheckpointError(path, "is not a zip archive (as torch.save writes checkpoints): the file is "
                                        "truncated or corrupt, or not a pdcmap checkpoint")
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except CheckpointError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError, NotImplementedError) as exc:
        raise CheckpointError(path, f"cannot be read as a zip archive; the file is truncated or corrupt "
                                    f"({type(exc).__name__}: {exc})") from None
    if bad is not None:
        raise CheckpointError(path, f"is corrupt: archive member {bad!r} fails its CRC check (the file was "
                                    "damaged after it was written); use an intact copy or train it again")


def read_torch_file(path: str | Path, what: str = "checkpoint") -> Any:
    """``torch.load`` of a file written by ``torch.save`` (``weights_only``, on the CPU),
    after :func:`check_archive`.

    Raises
    ------
    CheckpointError
        Missing (``"<what> file not found"``), truncated or corrupt file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(path, f"{what} file not found")
    check_archive(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, EOFError, UnpicklingError...
        raise CheckpointError(path, f"cannot be read; the file is truncated or corrupt ({type(exc).__name__}: "
                                    f"{str(exc).splitlines()[0] if str(exc) else 'no detail'})") from None


def check_format(content: Any, path: str | Path, fmt: str, version: int, what: str, written_by: str) -> None:
    """Raise :class:`CheckpointError` unless ``content`` (a loaded file) is a dictionary
    of format ``fmt`` and version ``version``; ``what`` names the kind of file in the
    message ("checkpoint"), ``written_by`` the command that writes it."""
    if not isinstance(content, dict) or content.get("format") != fmt:
        raise CheckpointError(path, f"not a pdcmap {what} (expected a file written by {written_by})")
    if content.get("version") != version:
        raise CheckpointError(path, f"{what} version {content.get('version')!r} is not supported "
                                    f"(this pdcmap reads version {version})")


def load_checkpoint(path: str | Path, kind: str | None = None) -> dict[str, Any]:
    """Read and check a checkpoint.

    Parameters
    ----------
    path : str or Path
    kind : {"model", "training"}, optional
        Require this kind ("model" accepts training checkpoints too: they hold the
        networks as well).

    Raises
    ------
    CheckpointError
        Missing, truncated or corrupt file (a member failing its CRC check,
        :func:`check_archive`); not a pdcmap checkpoint; unknown version; wrong kind;
        invalid model configuration.
    """
    path = Path(path)
    ckpt = read_torch_file(path, "checkpoint")
    check_format(ckpt, path, FORMAT, VERSION, "checkpoint", "pdcmap train")
    if ckpt.get("kind") not in KINDS:
        raise CheckpointError(path, f"unknown checkpoint kind {ckpt.get('kind')!r}")
    if kind == "training" and ckpt["kind"] != "training":
        raise CheckpointError(path, "is a model checkpoint without training state; it cannot be resumed")
    for key in ("model_config", "networks"):
        if not isinstance(ckpt.get(key), dict):
            raise CheckpointError(path, f"checkpoint lacks its {key!r} entry")
    try:
        ckpt["model_config_obj"] = model_config_from_dict(ckpt["model_config"])
    except ConfigError as exc:
        raise CheckpointError(path, f"invalid model configuration: {exc}") from None
    ckpt["path"] = str(path)
    return ckpt


def check_architecture(checkpoint: dict[str, Any], config: ModelConfig) -> None:
    """Raise :class:`CheckpointError` unless ``checkpoint`` was built like ``config``."""
    have = checkpoint["model_config_obj"].architecture()
    want = config.architecture()
    if have != want:
        diff = ", ".join(f"{k}: checkpoint {have.get(k)!r} vs config {want.get(k)!r}"
                         for k in sorted(set(have) | set(want)) if have.get(k) != want.get(k))
        raise CheckpointError(checkpoint.get("path"), f"checkpoint is of another architecture ({diff})")


def load_network(net: nn.Module, checkpoint: dict[str, Any], name: str,
                 prefix: str | None = None) -> None:
    """Load network ``name`` of ``checkpoint`` into ``net`` (strictly).

    With ``prefix`` (e.g. ``"encoder."``) only the parameters under it are loaded.

    Raises
    ------
    CheckpointError
        The checkpoint lacks the network, or its tensors do not fit ``net``.
    """
    path = checkpoint.get("path")
    state = checkpoint["networks"].get(name)
    if state is None:
        raise CheckpointError(path, f"checkpoint holds no {name!r} network "
                                    f"(it has {sorted(checkpoint['networks'])})")
    own = net.state_dict()
    if prefix is not None:
        state = {k: v for k, v in state.items() if k.startswith(prefix)}
        wanted = {k for k in own if k.startswith(prefix)}
        if set(state) != wanted:
            raise CheckpointError(path, f"network {name!r}: the checkpoint's {prefix!r} tensors do not match "
                                        f"the model's ({len(state)} vs {len(wanted)} tensors)")
        state = {**own, **state}
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    mismatched = [k for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or mismatched:
        parts = []
        if mismatched:
            k = mismatched[0]
            parts.append(f"{len(mismatched)} tensors of other shapes (e.g. {k}: checkpoint "
                         f"{tuple(state[k].shape)} vs model {tuple(own[k].shape)})")
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {missing[0]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (e.g. {unexpected[0]})")
        raise CheckpointError(path, f"network {name!r} is of another architecture: " + "; ".join(parts))
    net.load_state_dict(state)


def save_with_metadata(path: str | Path, out: str | Path, updates: dict[str, Any]) -> Path:
    """Copy the checkpoint ``path`` to ``out`` (atomically) with ``updates`` merged into
    its metadata (e.g. ``{"calibration": ...}``); weights and everything else unchanged.

    Raises
    ------
    CheckpointError
        For an unreadable ``path`` (:func:`load_checkpoint`).
    """
    ckpt = load_checkpoint(path)
    for key in ("model_config_obj", "path"):  # added by load_checkpoint, not stored
        ckpt.pop(key, None)
    ckpt["metadata"] = plain({**(ckpt.get("metadata") or {}), **updates})
    return save_checkpoint(out, ckpt)
