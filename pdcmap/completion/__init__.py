"""pdcmap.completion: depth-completion networks with per-pixel uncertainty.

Modules: :mod:`~pdcmap.completion.networks` (normal, boundary and completion networks),
:mod:`~pdcmap.completion.loss`, :mod:`~pdcmap.completion.train` (``pdcmap train``),
:mod:`~pdcmap.completion.pipeline` (inference), :mod:`~pdcmap.completion.export`
(ONNX files), :mod:`~pdcmap.completion.onnx_backend` (the pipeline run by ONNX Runtime),
:mod:`~pdcmap.completion.metrics` and :mod:`~pdcmap.completion.baselines`.
"""

import os as _os

# OpenMP threads that busy-wait between parallel regions make torch many times slower
# on a shared machine (measured 7x for a training step with the 2 cores busy); passive
# waiting costs little when the machine is idle. Effective only if torch is not yet
# imported; a value set by the user wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
