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
import warnings
from pathlib import Path

import torch

from pdcmap.completion.inputs import COMPLETION_CHANNELS
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.config import to_dict
from pdcmap.errors import ConfigError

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
    import onnx

    from pdcmap.io_utils import atomic_write_bytes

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
    outputs = ["depth_completed", "sigma"]
    out_path = Path(out_path)
    tmp = out_path.with_name(f".{out_path.name}.export.tmp")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer and deprecation chatter
        torch.onnx.export(net, args, str(tmp), dynamo=False, opset_version=opset, input_names=names,
                          output_names=outputs, dynamic_axes={n: {0: "batch"} for n in names + outputs})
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


class OnnxRuntimeModule(torch.nn.Module):
    """A :class:`~pdcmap.completion.pipeline.PipelineModule` run by ONNX Runtime.

    Drop-in for the torch module inside a pipeline (``CompletionPipeline(...,
    backend="onnxruntime")``): the graph is exported once per network input size (and
    kept in memory); inputs and outputs are torch tensors on the CPU.

    Parameters
    ----------
    module : PipelineModule
    threads : int
        ONNX Runtime intra-op threads (0 = its default).
    """

    def __init__(self, module: torch.nn.Module, threads: int = 0):
        super().__init__()
        self.module = copy.deepcopy(module).float().eval().to(memory_format=torch.contiguous_format)
        self.threads = threads
        self._sessions: dict[tuple[int, int], object] = {}

    def session(self, height: int, width: int):
        """The ONNX Runtime session for ``(height, width)`` inputs (exported on first use)."""
        import tempfile

        import onnxruntime as ort

        key = (int(height), int(width))
        if key not in self._sessions:
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "pipeline.onnx"
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    torch.onnx.export(self.module, (torch.rand(1, 3, *key), torch.rand(1, 1, *key)), str(path),
                                      dynamo=False, opset_version=17, input_names=["rgb", "depth"],
                                      output_names=["depth_completed", "sigma"],
                                      dynamic_axes={n: {0: "batch"} for n in ("rgb", "depth", "depth_completed",
                                                                               "sigma")})
                options = ort.SessionOptions()
                # Spinning worker threads slow everything down on a shared machine.
                options.add_session_config_entry("session.intra_op.allow_spinning", "0")
                if self.threads > 0:
                    options.intra_op_num_threads = self.threads
                self._sessions[key] = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        return self._sessions[key]

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sess = self.session(*rgb.shape[-2:])
        d, s = sess.run(None, {"rgb": rgb.detach().float().contiguous().cpu().numpy(),
                               "depth": depth.detach().float().contiguous().cpu().numpy()})
        return torch.from_numpy(d), torch.from_numpy(s)
