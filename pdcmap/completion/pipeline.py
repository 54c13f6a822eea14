"""Inference: normals -> boundaries -> completion, at model resolution, resized back.

>>> pipe = CompletionPipeline.from_checkpoint()            # doctest: +SKIP
>>> depth_c, sigma = pipe.complete(rgb, depth)             # doctest: +SKIP
>>> lower = pipe.lower_bound(rgb, depth, q=0.1)            # doctest: +SKIP

When the checkpoint carries a calibration (``pdcmap calibrate``, metadata key
``"calibration"``; :mod:`pdcmap.completion.calibration`), the sigma returned is the
calibrated one and :meth:`CompletionPipeline.lower_bound` gives the depth below which
the true depth lies with probability ``q``; ``calibrated=False`` keeps the network's
own sigma.

Frames are scaled to the model width (``ModelConfig.image_width``, aspect kept; depth by
nearest neighbour), padded to a multiple of 16 with invalid pixels, run through the
three networks, cropped and scaled back to the input size (nearest neighbour by
default, so no depth is interpolated across an occlusion edge).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence as TypingSequence

import numpy as np
import torch
from torch import nn

from pdcmap.completion.beyond_range import BeyondRangeHead, load_beyond_range
from pdcmap.completion.bound import LowerBoundHead, load_bound, lower_bounds
from pdcmap.completion.calibration import Calibration, hole_features
from pdcmap.completion.checkpoint import check_architecture, load_checkpoint, load_network
from pdcmap.completion.config import ModelConfig
from pdcmap.completion.heads import head_output, network_outputs
from pdcmap.completion.inputs import (
    aux_input,
    boundary_probabilities,
    completion_input,
    depth_to_tensor,
    pad_to,
    padded_size,
    resize_back,
    resize_nearest,
    resize_rgb,
    rgb_to_tensor,
    scaled_size,
)
from pdcmap.completion.layers import remove_spectral_norm
from pdcmap.completion.networks import BoundaryNet, CompletionNet, NormalNet, build_networks
from pdcmap.completion.onnx_backend import OnnxRuntimeModule
from pdcmap.errors import CheckpointError

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "default.pt"
#: The shipped model's sigma calibration (opt-in: ``pdcmap complete --calibration default``;
#: fitted on the training generator's validation scenes, see the model card).
DEFAULT_CALIBRATION = DEFAULT_MODEL.with_name("default.calibration.json")


class PipelineModule(nn.Module):
    """The three networks as one module: ``(rgb, depth) -> (depth_completed, sigma)``.

    Inputs at model resolution (height and width multiples of 16): ``rgb`` ``(B, 3, H,
    W)`` in [0, 1], ``depth`` ``(B, 1, H, W)`` metres (0 = invalid). Outputs ``(B, 1, H,
    W)`` metres. This is what :mod:`pdcmap.completion.export` exports to ONNX.
    """

    def __init__(self, normals: NormalNet, boundaries: BoundaryNet, completion: CompletionNet):
        super().__init__()
        self.normals = normals
        self.boundaries = boundaries
        self.completion = completion
        self.depth_norm_m = completion.config.depth_norm_m

    def auxiliary(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted normals ``(B, 3, H, W)`` and boundary probabilities ``(B, 2, H, W)``."""
        normals = self.normals(aux_input(rgb, depth, self.depth_norm_m))
        return normals, boundary_probabilities(self.boundaries(rgb))

    def completion_inputs(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """The completion network's input ``(B, 10, H, W)``, with the predicted normals and
        boundaries."""
        normals, boundary = self.auxiliary(rgb, depth)
        return completion_input(rgb, depth, normals.float(), boundary, self.depth_norm_m)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        depth_c, sigma = self.completion(self.completion_inputs(rgb, depth))
        return depth_c.float().clamp_min(0.0), sigma.float()


def _check_pair(rgb: np.ndarray, depth: np.ndarray, i: int | None = None) -> None:
    where = "" if i is None else f"frame {i}: "
    rgb = np.asarray(rgb) if rgb is not None else None
    depth = np.asarray(depth)
    if rgb is None:
        raise ValueError(f"{where}the completion network needs a colour image")
    if depth.ndim != 2:
        raise ValueError(f"{where}depth must be (H, W), got shape {depth.shape}")
    if rgb.shape != depth.shape + (3,):
        raise ValueError(f"{where}rgb shape {rgb.shape} does not match depth shape {depth.shape} (needs (H, W, 3))")
    if rgb.dtype != np.uint8:
        raise ValueError(f"{where}rgb must be uint8, got {rgb.dtype}")


class CompletionPipeline:
    """Depth completion with per-pixel uncertainty for whole frames.

    Parameters
    ----------
    module : PipelineModule
    config : ModelConfig
    device : str or torch.device
    batch_size : int
        Frames per forward pass in :meth:`complete_batch`.
    upsample : {"nearest", "bilinear"}
        How outputs are scaled back to the input size.
    channels_last : bool, optional
        Channels-last memory format (default: on for the torch module on CPU, where it
        measured 20 % faster).
    bf16 : bool
        bf16 autocast (fast only where the hardware supports bf16, e.g. AMX; 7x slower
        on this AVX2 machine; see ``benchmarks/bench_completion.py``).
    metadata : dict
        The checkpoint's metadata (training summary, metrics).
    calibration : Calibration, optional
        Applied to every sigma returned, and what :meth:`lower_bound` uses when there is
        no ``bound_head`` (None: the network's own sigma, and no lower bound).
    bound_head : LowerBoundHead, optional
        A learned lower bound (:mod:`pdcmap.completion.bound`) on this model's encoder:
        what :meth:`lower_bound` uses, at the head's levels (the torch module only).
    range_head : BeyondRangeHead, optional
        A beyond-range classifier (:mod:`pdcmap.completion.beyond_range`) on this
        model's encoder: what :meth:`beyond_range_probability` uses (the torch module only).
    """

    def __init__(self, module: PipelineModule, config: ModelConfig, device: str | torch.device = "cpu",
                 batch_size: int = 4, upsample: str = "nearest", channels_last: bool | None = None,
                 bf16: bool = False, metadata: dict | None = None, calibration: Calibration | None = None,
                 bound_head: LowerBoundHead | None = None, range_head: BeyondRangeHead | None = None):
        if upsample not in ("nearest", "bilinear"):
            raise ValueError(f"upsample must be 'nearest' or 'bilinear', got {upsample!r}")
        self.device = torch.device(device)
        if channels_last is None:  # measured faster on CPU (benchmarks/bench_completion.py)
            channels_last = self.device.type == "cpu" and isinstance(module, PipelineModule)
        self.module = module.eval().to(self.device)
        if channels_last:
            self.module = self.module.to(memory_format=torch.channels_last)
        self.config = config
        self.batch_size = max(1, int(batch_size))
        self.upsample = upsample
        self.channels_last = channels_last
        self.bf16 = bf16
        self.metadata = metadata or {}
        self.calibration = calibration
        self.bound_head = None
        if bound_head is not None:
            self._set_bound_head(bound_head)
        self.range_head = None
        if range_head is not None:
            self._set_range_head(range_head)

    def _set_bound_head(self, head: LowerBoundHead) -> None:
        self._require_torch_module("a lower-bound head")
        self.bound_head = head.eval().to(self.device)

    def _set_range_head(self, head: BeyondRangeHead) -> None:
        self._require_torch_module("a beyond-range classifier")
        self.range_head = head.eval().to(self.device)

    def _require_torch_module(self, what: str = "a lower-bound head") -> None:
        if not isinstance(self.module, PipelineModule):
            raise ValueError(f"{what} runs with the torch pipeline only (not an exported model)")

    def attach_bound(self, path: str | Path, checkpoint: str | Path | None = None) -> None:
        """Load the lower-bound head ``path`` (``"default"``: the shipped one) for this
        pipeline's networks and use it for :meth:`lower_bound` from now on; ``checkpoint``
        is the file the networks came from, whose SHA-256 the head must record.

        Raises
        ------
        CheckpointError
            From :func:`~pdcmap.completion.bound.load_bound`.
        ValueError
            An exported (ONNX) pipeline.
        """
        self._require_torch_module()  # before loading: an exported model has no networks to fit
        self._set_bound_head(load_bound(path, self.module.completion, checkpoint)[0])

    def attach_beyond_range(self, path: str | Path, checkpoint: str | Path | None = None) -> None:
        """Load the beyond-range classifier ``path`` (``"default"``: the shipped one) for
        this pipeline's networks and use it for :meth:`beyond_range_probability`;
        ``checkpoint``: the model's file, whose SHA-256 the classifier must record.

        Raises
        ------
        CheckpointError
            From :func:`~pdcmap.completion.beyond_range.load_beyond_range`.
        ValueError
            For an exported (ONNX) model.
        """
        self._require_torch_module("a beyond-range classifier")
        self._set_range_head(load_beyond_range(path, self.module.completion, checkpoint)[0])

    @classmethod
    def from_networks(cls, normals: NormalNet, boundaries: BoundaryNet, completion: CompletionNet,
                      **kwargs) -> "CompletionPipeline":
        """A pipeline over copies of trained networks (spectral norms baked in).

        The copies are rebuilt from the configuration and state dicts (a deep copy of
        a parametrised module would share its class with the original).
        """
        config = completion.config
        built = build_networks(config)
        copies = (built["normals"], built["boundaries"], built["completion"])
        for copy, net in zip(copies, (normals, boundaries, completion)):
            copy.load_state_dict(net.state_dict())
        module = PipelineModule(*copies)
        return cls(remove_spectral_norm(module.eval()), config, **kwargs)

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None, device: str | torch.device = "cpu",
                        **kwargs) -> "CompletionPipeline":
        """Load a model (or training) checkpoint; ``None`` = the shipped default model.

        Keyword arguments go to the constructor, plus ``backend``: ``"torch"``
        (default) or ``"onnxruntime"`` (the networks exported to ONNX and run by ONNX
        Runtime on the CPU), and ``calibrated`` (default True: apply the calibration
        the checkpoint carries, if any; False: the network's own sigma); a
        ``calibration`` given replaces the checkpoint's; ``lower_bound``: a learned
        lower-bound head file for this checkpoint (``"default"``: the shipped model's,
        :data:`~pdcmap.completion.bound.DEFAULT_BOUND`; :func:`~pdcmap.completion.bound.load_bound`);
        ``beyond_range``: a beyond-range classifier file for this checkpoint (``"default"``:
        the shipped model's, :data:`~pdcmap.completion.beyond_range.DEFAULT_BEYOND_RANGE`).

        Raises
        ------
        CheckpointError
            Missing, truncated or foreign file, networks of another architecture, or a
            corrupt calibration.
        """
        calibrated = bool(kwargs.pop("calibrated", True))
        bound_file = kwargs.pop("lower_bound", None)
        range_file = kwargs.pop("beyond_range", None)
        if path is None:
            path = DEFAULT_MODEL
            if not path.is_file():
                raise CheckpointError(path, "the shipped default model is missing; train one with "
                                            "`pdcmap train --config pdcmap/configs/default.yaml` or pass a checkpoint")
        backend = kwargs.pop("backend", "torch")
        if backend not in ("torch", "onnxruntime"):
            raise ValueError(f"backend must be 'torch' or 'onnxruntime', got {backend!r}")
        ckpt = load_checkpoint(path, kind="model")
        config: ModelConfig = ckpt["model_config_obj"]
        check_architecture(ckpt, config)
        built = build_networks(config)
        normals, boundaries, completion = built["normals"], built["boundaries"], built["completion"]
        load_network(normals, ckpt, "normals")
        load_network(boundaries, ckpt, "boundaries")
        load_network(completion, ckpt, "completion")
        module = remove_spectral_norm(PipelineModule(normals, boundaries, completion).eval())
        if bound_file is not None and backend != "torch":
            raise ValueError("a lower-bound head runs with the torch backend only")
        if range_file is not None and backend != "torch":
            raise ValueError("a beyond-range classifier runs with the torch backend only")
        if backend == "onnxruntime":
            module = OnnxRuntimeModule(module)
        metadata = ckpt.get("metadata", {})
        calibration = None
        if "calibration" in kwargs:  # given explicitly: replaces the checkpoint's
            calibration = kwargs.pop("calibration")
        elif calibrated and isinstance(metadata, dict) and metadata.get("calibration") is not None:
            calibration = Calibration.from_dict(metadata["calibration"], path)
        pipe = cls(module, config, device=device, metadata=metadata, calibration=calibration, **kwargs)
        if bound_file is not None:
            pipe.attach_bound(bound_file, path)
        if range_file is not None:
            pipe.attach_beyond_range(range_file, path)
        return pipe

    def model_size(self, height: int, width: int) -> tuple[tuple[int, int], tuple[int, int]]:
        """``((h, w), (H, W))``: the scaled frame size and the padded network size."""
        scaled = scaled_size(height, width, self.config.image_width)
        return scaled, padded_size(*scaled, self.config.multiple)

    @torch.inference_mode()
    def run_tensors(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Networks on model-resolution tensors (see :class:`PipelineModule`)."""
        rgb, depth = self._on_device(rgb, depth)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            return self.module(rgb, depth)

    def _on_device(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Inputs on the pipeline's device, in its memory format."""
        rgb, depth = rgb.to(self.device), depth.to(self.device)
        if self.channels_last:
            rgb = rgb.contiguous(memory_format=torch.channels_last)
            depth = depth.contiguous(memory_format=torch.channels_last)
        return rgb, depth

    def complete(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Complete one frame.

        Parameters
        ----------
        rgb : ndarray, (H, W, 3) uint8
        depth : ndarray, (H, W) float32
            Metres; 0 or NaN = no measurement.

        Returns
        -------
        depth_completed, sigma : ndarray, (H, W) float32
            Metres, at the input resolution; sigma calibrated when the pipeline has a
            calibration.
        """
        return self.complete_batch([rgb], [depth])[0]

    def complete_batch(self, rgbs: TypingSequence[np.ndarray], depths: TypingSequence[np.ndarray],
                       batch_size: int | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Complete several frames (batched by size); returns ``[(depth, sigma), ...]``
        (sigma calibrated when the pipeline has a calibration)."""
        return [(d, s) for d, s, _ in self.complete_batch_with_bounds(rgbs, depths, (), batch_size)]

    @torch.no_grad()
    def auxiliary_outputs(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The normal and boundary networks' outputs for one frame, at its resolution.

        Parameters
        ----------
        rgb : ndarray, (H, W, 3) uint8
        depth : ndarray, (H, W)
            Raw depth (m); 0 or NaN = no measurement.

        Returns
        -------
        normals : ndarray, (H, W, 3) float32
            Unit normals in the camera frame, as the completion network is fed them.
        boundaries : ndarray, (H, W, 2) float32
            Occlusion-boundary probabilities (the boundary classes of :class:`BoundaryNet`).
        """
        if not isinstance(self.module, PipelineModule):
            raise ValueError("the auxiliary outputs need the torch pipeline (not an exported model)")
        _check_pair(rgb, depth, None)
        h, w = np.shape(depth)
        scaled, padded = self.model_size(h, w)
        rgb_t = pad_to(resize_rgb(rgb_to_tensor(np.asarray(rgb)[None]), scaled), padded).to(self.device)
        depth_t = pad_to(resize_nearest(depth_to_tensor(np.asarray(depth, np.float32)[None]), scaled),
                         padded).to(self.device)
        normals, boundary = self.module.auxiliary(rgb_t, depth_t)
        normals = resize_back(normals[..., :scaled[0], :scaled[1]].float().cpu(), (h, w), self.upsample)
        boundary = resize_back(boundary[..., :scaled[0], :scaled[1]].float().cpu(), (h, w), self.upsample)
        normals = torch.nn.functional.normalize(normals, dim=1, eps=1e-6)
        return (normals[0].permute(1, 2, 0).numpy().astype(np.float32),
                boundary[0].permute(1, 2, 0).numpy().astype(np.float32))

    def _require_calibration(self) -> Calibration:
        if self.calibration is None:
            raise ValueError("this model carries no calibration or lower-bound head, so it gives no lower bound; "
                             "fit one with `pdcmap calibrate --checkpoint PT --data DIR... --out PT2` or train a "
                             "head with `pdcmap train-bound`")
        return self.calibration

    def lower_bound(self, rgb: np.ndarray, depth: np.ndarray, q: float = 0.1) -> np.ndarray:
        """Depth below which the true depth lies with probability ``q``, (H, W) float32 metres.

        From the lower-bound head if the pipeline has one, else from the calibration.

        Raises
        ------
        ValueError
            Without either, or ``q`` outside the head's or the calibration's levels.
        """
        return self.complete_with_bounds(rgb, depth, (q,))[2][float(q)]

    def complete_with_bounds(self, rgb: np.ndarray, depth: np.ndarray, qs: TypingSequence[float] = (0.1,)
                             ) -> tuple[np.ndarray, np.ndarray, dict[float, np.ndarray]]:
        """One frame: ``(depth, calibrated sigma, {q: lower bound})`` (metres)."""
        return self.complete_batch_with_bounds([rgb], [depth], qs)[0]

    def complete_batch_with_bounds(self, rgbs: TypingSequence[np.ndarray], depths: TypingSequence[np.ndarray],
                                   qs: TypingSequence[float] = (0.1,), batch_size: int | None = None
                                   ) -> list[tuple[np.ndarray, np.ndarray, dict[float, np.ndarray]]]:
        """Several frames: ``[(depth, sigma, {q: lower bound}), ...]``; ``qs`` empty
        gives no bounds (and needs no calibration or head). Bounds come from the
        lower-bound head if there is one, else from the calibration."""
        qs = [float(q) for q in qs]
        use_head = bool(qs) and self.bound_head is not None
        if use_head:
            levels = self.bound_head.levels
            index = {q: next((k for k, lv in enumerate(levels) if math.isclose(q, lv)), None) for q in qs}
            missing = [q for q, k in index.items() if k is None]
            if missing:
                raise ValueError(f"the lower-bound head has levels {list(levels)}, not {missing}")
        cal = self._require_calibration() if qs and not use_head else self.calibration
        out = []
        head = self.bound_head if use_head else None
        for raw, outputs in zip(depths, self._network_batch(rgbs, depths, batch_size, head)):
            d, s = outputs[0], outputs[1]
            bounds: dict[float, np.ndarray] = {}
            if use_head:
                lows = lower_bounds(d, outputs[2])
                bounds = {q: lows[index[q]] for q in qs}
            if cal is None:
                out.append((d, s, bounds))
                continue
            features = hole_features(raw, d, s)
            if not use_head:
                bounds = {q: cal.lower_bound(raw, d, s, q, features) for q in qs}
            out.append((d, cal.calibrated_sigma(raw, d, s, features), bounds))
        return out

    def beyond_range_probability(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """The probability (H, W) float32 that each pixel's surface lies beyond the
        sensor's range (meaningful on hole pixels; :mod:`pdcmap.completion.beyond_range`).

        Raises
        ------
        ValueError
            Without a beyond-range classifier (:meth:`attach_beyond_range`).
        """
        return self.beyond_range_batch([rgb], [depth])[0]

    def beyond_range_batch(self, rgbs: TypingSequence[np.ndarray], depths: TypingSequence[np.ndarray],
                           batch_size: int | None = None) -> list[np.ndarray]:
        """:meth:`beyond_range_probability` of several frames."""
        if self.range_head is None:
            raise ValueError("this pipeline has no beyond-range classifier; load one with "
                             "attach_beyond_range (`pdcmap train-range` trains one)")
        # The classifier reads the encoder only: the depth and sigma decoders are not run.
        return [outputs[0][0] for outputs in self._network_batch(rgbs, depths, batch_size, self.range_head,
                                                                 head_only=True)]

    def complete_batch_with_beyond_range(self, rgbs: TypingSequence[np.ndarray], depths: TypingSequence[np.ndarray],
                                         batch_size: int | None = None
                                         ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Several frames: ``[(depth, sigma, beyond-range probability), ...]`` from one
        pass of the network each (what :meth:`complete_batch` and
        :meth:`beyond_range_batch` give separately; sigma calibrated when the pipeline
        has a calibration)."""
        if self.range_head is None:
            raise ValueError("this pipeline has no beyond-range classifier; load one with "
                             "attach_beyond_range (`pdcmap train-range` trains one)")
        out = []
        for raw, (d, s, p) in zip(depths, self._network_batch(rgbs, depths, batch_size, self.range_head)):
            if self.calibration is not None:
                s = self.calibration.calibrated_sigma(raw, d, s, hole_features(raw, d, s))
            out.append((d, s, p[0]))
        return out

    def _network_batch(self, rgbs: TypingSequence[np.ndarray], depths: TypingSequence[np.ndarray],
                       batch_size: int | None = None, head: torch.nn.Module | None = None,
                       head_only: bool = False) -> list[tuple[np.ndarray, ...]]:
        """The networks' own ``[(depth, sigma), ...]`` at the input resolution; with a
        ``head`` on the completion encoder (a lower-bound head) also its output
        ``(channels, H, W)``; with ``head_only`` that output alone, ``[(output,), ...]``
        (the decoders are not run)."""
        if len(rgbs) != len(depths):
            raise ValueError(f"{len(rgbs)} colour images but {len(depths)} depth images")
        for i, (rgb, depth) in enumerate(zip(rgbs, depths)):
            _check_pair(rgb, depth, i if len(depths) > 1 else None)
        bs = batch_size or self.batch_size
        out: list[tuple[np.ndarray, ...] | None] = [None] * len(depths)
        by_shape: dict[tuple[int, int], list[int]] = {}
        for i, d in enumerate(depths):
            by_shape.setdefault(np.shape(d), []).append(i)
        for (h, w), idx in by_shape.items():
            scaled, padded = self.model_size(h, w)
            for lo in range(0, len(idx), bs):
                chunk = idx[lo:lo + bs]
                rgb = rgb_to_tensor(np.stack([rgbs[i] for i in chunk]))
                depth = depth_to_tensor(np.stack([np.asarray(depths[i], np.float32) for i in chunk]))
                rgb = pad_to(resize_rgb(rgb, scaled), padded)
                depth = pad_to(resize_nearest(depth, scaled), padded)
                if head is None:
                    outputs = self.run_tensors(rgb, depth)
                else:
                    outputs = self._run_with_head(rgb, depth, head, head_only)
                outputs = [resize_back(t[..., :scaled[0], :scaled[1]].float().cpu(), (h, w), self.upsample)
                           for t in outputs]
                images = 0 if head_only else 2  # depth and sigma come as (B, 1, H, W), a head's as (B, C, H, W)
                for j, i in enumerate(chunk):
                    out[i] = tuple(t[j, 0].numpy().astype(np.float32) if k < images else t[j].numpy().astype(np.float32)
                                   for k, t in enumerate(outputs))
        return out  # type: ignore[return-value]

    @torch.inference_mode()
    def _run_with_head(self, rgb: torch.Tensor, depth: torch.Tensor, head: torch.nn.Module,
                       head_only: bool = False) -> tuple[torch.Tensor, ...]:
        """Depth, sigma and ``head``'s output on model-resolution tensors (one network
        pass), or with ``head_only`` the head's output alone (the decoders skipped)."""
        rgb, depth = self._on_device(rgb, depth)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            if head_only:
                return (head_output(self.module, head, rgb, depth),)
            return network_outputs(self.module, head, rgb, depth)

    def __repr__(self) -> str:
        c = self.config
        return (f"CompletionPipeline(variant={c.variant!r}, width={c.width}, image_width={c.image_width}, "
                f"device={self.device}, calibrated={self.calibration is not None}, "
                f"lower_bound_head={self.bound_head is not None}, beyond_range={self.range_head is not None})")
