"""pdcmap.completion: depth-completion networks with per-pixel uncertainty.

Modules: :mod:`~pdcmap.completion.networks` (normal, boundary and completion networks,
built from :mod:`~pdcmap.completion.layers`), :mod:`~pdcmap.completion.inputs` (network
input tensors), :mod:`~pdcmap.completion.loss`, :mod:`~pdcmap.completion.config`,
:mod:`~pdcmap.completion.dataset` (training data), :mod:`~pdcmap.completion.train`
(``pdcmap train``), :mod:`~pdcmap.completion.checkpoint`,
:mod:`~pdcmap.completion.pipeline` (inference), :mod:`~pdcmap.completion.export` (ONNX
files), :mod:`~pdcmap.completion.onnx_backend` (the pipeline run by ONNX Runtime),
:mod:`~pdcmap.completion.baselines` (IP-Basic, Telea, nearest-valid fill),
:mod:`~pdcmap.completion.geometric` (the ``geometry`` method, with per-pixel provenance),
:mod:`~pdcmap.completion.hybrid` (``hybrid``: geometry and the network per pixel),
:mod:`~pdcmap.completion.methods`
(a method by name), :mod:`~pdcmap.completion.sources` (where a command's completions come
from: a model, a baseline or a folder), :mod:`~pdcmap.completion.completed_io` (the
folders ``pdcmap complete`` writes), :mod:`~pdcmap.completion.metrics`,
:mod:`~pdcmap.completion.evaluate` (``pdcmap eval-completion``),
:mod:`~pdcmap.completion.calibration` and :mod:`~pdcmap.completion.bound` (a calibrated
sigma and lower bounds, post hoc or learnt by a quantile head),
:mod:`~pdcmap.completion.ablation` and :mod:`~pdcmap.completion.panel` (figures).
"""

import os as _os

# OpenMP threads that busy-wait between parallel regions make torch many times slower
# on a shared machine (measured 7x for a training step with the 2 cores busy); passive
# waiting costs little when the machine is idle. Effective only if torch is not yet
# imported; a value set by the user wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
