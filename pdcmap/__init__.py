"""pdcmap: volumetric occupancy mapping with probabilistic depth completion.

Sub-packages mirror the system's four parts:

- :mod:`pdcmap.data`: RGB-D frames, sequence readers, procedural scenes, sensor model.
- :mod:`pdcmap.completion`: depth-completion networks with per-pixel uncertainty.
- :mod:`pdcmap.mapping`: the multi-resolution probabilistic occupancy map.
- :mod:`pdcmap.evaluation`: fusion strategies and the evaluation protocol.
"""

__version__ = "0.1.0"
