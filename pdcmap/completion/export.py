"""ONNX export of the full pipeline or of the completion network (``pdcmap export-onnx``).

The exported graph works at model resolution (the frame scaled to the model width and
padded to a multiple of 16, as :class:`~pdcmap.completion.pipeline.CompletionPipeline`
does outside the networks) with a dynamic batch dimension:

- ``pipeline``: inputs ``rgb`` ``(B, 3, H, W)`` float32 in [0, 1] and ``depth``
  ``(B, 1, H, W)`` metres (0 = invalid); outputs ``depth_completed`` and ``sigma``
  ``(B, 1, H, W)`` metres.
- ``completion``: input ``x`` ``(B, 10, H, W)`` (see :mod:`pdcmap.completion.inputs`);
  outputs ``depth_completed`` and ``sigma``.

The model's frame and network sizes, the depth normalisation and the checkpoint's
configuration are stored in the ONNX metadata.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import torch

from pdcmap.completion.inputs import COMPLETION_CHANNELS
from pdcmap.completion.onnx_backend import OnnxRuntimeModule, trace_onnx
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.config import to_dict
from pdcmap.errors import ConfigError
from pdcmap.io_utils import atomic_write_bytes

__all__ = ["WHAT", "OnnxRuntimeModule", "export_onnx"]  # OnnxRuntimeModule lives in onnx_backend

WHAT = ("pipeline", "completion")


def export_onnx(out_path: str | Path, checkpoint: str | Path | None = None, what: str = "pipeline",
                frame_size: tuple[int, int] = (320, 240), opset: int = 17,
                pipeline: CompletionPipeline | None = None) -> Path:
    """Export a model to ONNX.

    Parameters
    ----------
    out_path : str or Path
        The ``.onnx`` file (written atomically).
    checkpoint : str or Path, optional
        Model checkpoint (None = the shipped default); ignored when ``pipeline`` is given.
    what : {"pipeline", "completion"}
    frame_size : (int, int)
        Frame ``(width, height)`` the graph is made for; the graph's size is that frame
        scaled to the model width and padded.
    opset : int
    pipeline : CompletionPipeline, optional
        Export this pipeline's networks.

    Returns
    -------
    Path
    """
    # Optional extra (pdcmap[export]): needed only to write the file.
    import onnx

    if what not in WHAT:
        raise ConfigError(f"what must be one of {WHAT}, got {what!r}")
    pipe = pipeline or CompletionPipeline.from_checkpoint(checkpoint)
    module = copy.deepcopy(pipe.module).float().eval().to("cpu").to(memory_format=torch.contiguous_format)
    width, height = int(frame_size[0]), int(frame_size[1])
    scaled, padded = pipe.model_size(height, width)
    if what == "pipeline":
        args = (torch.rand(1, 3, *padded), torch.rand(1, 1, *padded) * 5.0)
        names, net = ["rgb", "depth"], module
    else:
        args = (torch.rand(1, COMPLETION_CHANNELS, *padded),)
        names, net = ["x"], module.completion
    out_path = Path(out_path)
    tmp = out_path.with_name(f".{out_path.name}.export.tmp")
    trace_onnx(net, args, tmp, names, opset)
    model = onnx.load(str(tmp))
    tmp.unlink()
    meta = {
        "pdcmap_export": what,
        "frame_size_wh": json.dumps([width, height]),
        "scaled_size_hw": json.dumps(list(scaled)),
        "network_size_hw": json.dumps(list(padded)),
        "depth_norm_m": str(pipe.config.depth_norm_m),
        "model_config": json.dumps(to_dict(pipe.config)),
    }
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    atomic_write_bytes(out_path, model.SerializeToString())
    return out_path
