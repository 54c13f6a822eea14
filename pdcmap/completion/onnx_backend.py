"""The ONNX Runtime backend of :class:`~pdcmap.completion.pipeline.CompletionPipeline`.

:func:`trace_onnx` turns a network into an ONNX graph (what ``pdcmap export-onnx``
writes, :mod:`pdcmap.completion.export`); :class:`OnnxRuntimeModule` runs a pipeline's
networks through such graphs in ONNX Runtime (``CompletionPipeline.from_checkpoint(...,
backend="onnxruntime")``). ONNX Runtime is an optional extra (``pdcmap[export]``).
"""

from __future__ import annotations

import copy
import tempfile
import warnings
from pathlib import Path
from typing import Sequence as TypingSequence

import torch

OUTPUT_NAMES: tuple[str, ...] = ("depth_completed", "sigma")


def trace_onnx(net: torch.nn.Module, args: tuple[torch.Tensor, ...], path: str | Path,
               input_names: TypingSequence[str], opset: int = 17) -> None:
    """Trace ``net`` on example inputs into the ONNX file ``path``.

    Parameters
    ----------
    net : torch.nn.Module
        Returns ``(depth_completed, sigma)``.
    args : tuple of Tensor
        Example inputs ``(1, C, H, W)``; the graph keeps their ``H, W`` and has a dynamic
        batch dimension on every input and output.
    path : str or Path
    input_names : sequence of str
        One name per input.
    opset : int
        ONNX operator set.
    """
    names = list(input_names) + list(OUTPUT_NAMES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer and deprecation chatter
        torch.onnx.export(net, args, str(path), dynamo=False, opset_version=opset, input_names=list(input_names),
                          output_names=list(OUTPUT_NAMES), dynamic_axes={n: {0: "batch"} for n in names})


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
        # Optional extra (pdcmap[export]): needed only when this backend is used.
        import onnxruntime as ort

        key = (int(height), int(width))
        if key not in self._sessions:
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "pipeline.onnx"
                trace_onnx(self.module, (torch.rand(1, 3, *key), torch.rand(1, 1, *key)), path, ["rgb", "depth"])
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
