"""Completion methods by name: the trained network or a classical baseline.

Every method is a :class:`Completer`, the interface of
:class:`pdcmap.completion.pipeline.CompletionPipeline`: ``complete(rgb, depth) ->
(depth_completed, sigma)`` and, optionally, ``complete_batch(rgbs, depths)``. A method
that needs the frame's camera (``geometry``, :mod:`pdcmap.completion.geometric`,
``hybrid``, :mod:`pdcmap.completion.hybrid`, and ``residual``,
:mod:`pdcmap.completion.residual`) says so
with a true ``needs_geometry`` attribute and takes ``complete(rgb, depth, intrinsics=,
T_WC=)``; :func:`complete_frame` and :func:`complete_many` pass them (and raise a
:class:`~pdcmap.errors.ConfigError` if the caller has none).
:func:`load_method` builds one from a name and a checkpoint; :func:`complete_many` runs
one on a batch of frames, and :func:`check_completion_shape` is the one check that a
completion fits its raw depth image. The sources of completions for a whole sequence
(a method run on the fly, or a ``pdcmap complete`` folder) are in
:mod:`pdcmap.completion.sources`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from pdcmap.completion.baselines import BASELINES, get_baseline
from pdcmap.completion.calibration import Calibration
from pdcmap.completion.geometric import GeometryCompletion
from pdcmap.completion.hybrid import HybridCompletion
from pdcmap.completion.names import GEOMETRY, HYBRID, NETWORK, RESIDUAL
from pdcmap.errors import ConfigError, DataError

# Importing this module (and :mod:`~pdcmap.completion.sources`, which every mapping
# command uses) does not load torch: :func:`load_method` imports the network modules when
# it builds one (importing torch costs about 0.2 GB of resident memory).


class Completer(Protocol):
    """Anything that completes one depth image with a per-pixel sigma."""

    def complete(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def method_names() -> list[str]:
    """Names accepted by :func:`load_method`."""
    return [NETWORK, GEOMETRY, HYBRID, RESIDUAL, *sorted(BASELINES)]


def load_method(method: str = NETWORK, checkpoint: str | Path | None = None, calibrated: bool = True,
                calibration: Calibration | None = None) -> Completer:
    """Build a completion method.

    Parameters
    ----------
    method : str
        ``'network'`` (the trained model of ``checkpoint``, or the shipped default),
        ``'geometry'`` (:class:`~pdcmap.completion.geometric.GeometryCompletion`, which
        needs each frame's intrinsics and pose), ``'hybrid'``
        (:class:`~pdcmap.completion.hybrid.HybridCompletion`: the geometry method and the
        network, per pixel; needs the camera too), ``'residual'``
        (:class:`~pdcmap.completion.residual.ResidualCompletion`: the geometry method
        corrected by the residual network of ``checkpoint``, or the shipped one; needs the
        camera) or a baseline name (``'ipbasic'``,
        ``'nearest'``, ``'telea'``).
    checkpoint : str or Path, optional
        Checkpoint of the network; only with ``method='network'``, ``'hybrid'`` (its
        network) or ``'residual'`` (a residual model).
    calibrated : bool
        Apply the checkpoint's sigma calibration, if it has one (network and hybrid only).
    calibration : Calibration, optional
        Apply this calibration instead (e.g. :func:`~pdcmap.completion.calibration.load_calibration`
        of a calibration file); network and hybrid only.

    Raises
    ------
    ConfigError
        Unknown method, or a checkpoint given with a baseline.
    CheckpointError
        From the pipeline, for a missing, truncated or incompatible checkpoint.
    """
    key = method.strip().lower()
    if key in BASELINES or key == GEOMETRY:
        what = "method" if key == GEOMETRY else "baseline"
        if checkpoint is not None:
            raise ConfigError(f"--checkpoint applies to the network only, not to the {what} {method!r}")
        if calibration is not None:
            raise ConfigError(f"--calibration applies to the network only, not to the {what} {method!r}")
        return GeometryCompletion() if key == GEOMETRY else get_baseline(key)
    if key == RESIDUAL:
        from pdcmap.completion.residual import ResidualCompletion

        if calibration is not None:
            raise ConfigError(f"--calibration applies to the network only, not to the method {method!r}")
        return ResidualCompletion.from_checkpoint(None if checkpoint is None else Path(checkpoint))
    if key not in (NETWORK, HYBRID):
        raise ConfigError(f"unknown completion method {method!r}; known: {', '.join(method_names())}")
    from pdcmap.completion.pipeline import CompletionPipeline

    extra = {} if calibration is None else {"calibration": calibration}
    network = CompletionPipeline.from_checkpoint(None if checkpoint is None else Path(checkpoint),
                                                 calibrated=calibrated, **extra)
    return HybridCompletion(network) if key == HYBRID else network


def _size(shape: tuple[int, ...]) -> str:
    """``(H, W)`` -> ``"WxH"``."""
    return "x".join(str(v) for v in reversed(shape))


def check_completion_shape(depth: np.ndarray, sigma: np.ndarray, raw_shape: tuple[int, ...],
                           where: str | Path | None, frame: int | None = None) -> None:
    """Raise :class:`DataError` unless ``depth`` and ``sigma`` have the raw depth's shape.

    Parameters
    ----------
    depth, sigma : ndarray
        A completion: completed depth and sigma, each (H, W).
    raw_shape : tuple of int
        ``(H, W)`` of the raw depth image it completes.
    where : str or Path or None
        What the error names (the completion folder, model or method).
    frame : int, optional
        Index of the frame in its sequence, named in the error.
    """
    if depth.shape != tuple(raw_shape) or sigma.shape != tuple(raw_shape):
        raise DataError(
            where,
            ("" if frame is None else f"frame {frame}: ")
            + f"completed depth is {_size(depth.shape)} (sigma {_size(sigma.shape)}) but the raw depth is "
              f"{_size(tuple(raw_shape))} (mismatched resolutions)",
        )


def _as_pairs(out: Any, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Normalise a ``complete_batch`` result to a list of ``(depth, sigma)`` pairs.

    Accepted: a list of pairs, or a pair ``(depths, sigmas)`` of lists or of stacked
    ``(N, H, W)`` arrays.
    """
    if isinstance(out, tuple) and len(out) == 2:
        depths, sigmas = out
        stacked = isinstance(depths, np.ndarray) and depths.ndim == 3
        listed = isinstance(depths, (list, tuple)) and len(depths) == n and all(
            isinstance(d, np.ndarray) and d.ndim == 2 for d in depths)
        if stacked or (listed and not (n == 2 and isinstance(depths, tuple))):
            return list(zip(list(depths), list(sigmas)))
    return [tuple(pair) for pair in out]  # type: ignore[misc]


def needs_geometry(method: Any) -> bool:
    """Whether ``method`` needs each frame's intrinsics and pose (``needs_geometry``)."""
    return bool(getattr(method, "needs_geometry", False))


def complete_frame(method: Completer, rgb: np.ndarray, depth: np.ndarray, intrinsics: Any = None,
                   T_WC: np.ndarray | None = None, name: str = "method") -> tuple[np.ndarray, np.ndarray]:
    """``method.complete(rgb, depth)``, with ``intrinsics=`` and ``T_WC=`` for a method
    that needs them (:func:`needs_geometry`).

    Raises
    ------
    ConfigError
        If the method needs the camera and ``intrinsics`` or ``T_WC`` is None.
    """
    if not needs_geometry(method):
        return method.complete(rgb, depth)
    if intrinsics is None or T_WC is None:
        raise ConfigError(f"{name}: this completion method needs each frame's camera intrinsics and pose, "
                          "and none were given")
    return method.complete(rgb, depth, intrinsics=intrinsics, T_WC=T_WC)  # type: ignore[call-arg]


def complete_many(
    method: Completer, rgbs: list[np.ndarray], depths: list[np.ndarray], name: str = "method",
    intrinsics: list[Any] | None = None, poses: list[np.ndarray] | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Run ``method`` on a batch of frames (``complete_batch`` when it has one).

    ``intrinsics`` and ``poses`` (one per frame) are passed to a method that needs them
    (:func:`complete_frame`), and ignored otherwise.

    Returns
    -------
    list of (depth_completed (H, W) float32, sigma (H, W) float32)

    Raises
    ------
    ValueError
        If the method returns another number of images than it was given.
    ConfigError
        A method that needs the camera, without ``intrinsics`` and ``poses`` for each frame.
    DataError
        If it returns images of another shape (:func:`check_completion_shape`).
    """
    if len(rgbs) != len(depths):
        raise ValueError(f"{len(rgbs)} colour images but {len(depths)} depth images")
    batch = getattr(method, "complete_batch", None)
    if needs_geometry(method):
        n = len(depths)
        if intrinsics is None or poses is None or len(intrinsics) != n or len(poses) != n:
            raise ConfigError(f"{name}: this completion method needs each frame's camera intrinsics and pose, "
                              f"and {'none were' if intrinsics is None or poses is None else 'not all were'} given")
        pairs = [complete_frame(method, rgb, depth, k, T, name)
                 for rgb, depth, k, T in zip(rgbs, depths, intrinsics, poses)]
    elif batch is not None and len(depths) > 1:
        pairs = _as_pairs(batch(list(rgbs), list(depths)), len(depths))
    else:
        pairs = [method.complete(rgb, depth) for rgb, depth in zip(rgbs, depths)]
    if len(pairs) != len(depths):
        raise ValueError(f"{name}: returned {len(pairs)} completions for {len(depths)} frames")
    out = []
    for (d, s), raw in zip(pairs, depths):
        d = np.asarray(d, dtype=np.float32)
        s = np.asarray(s, dtype=np.float32)
        check_completion_shape(d, s, raw.shape, name)
        out.append((d, s))
    return out
