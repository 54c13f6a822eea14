"""The names of the completion methods that are not classical baselines.

Kept in a module that imports nothing, so that the modules defining the methods and
:mod:`pdcmap.completion.methods` (which must not load torch: the mapping commands import
it) share one definition of each.
"""

#: The trained completion network (:class:`~pdcmap.completion.pipeline.CompletionPipeline`).
NETWORK = "network"
#: Room planes and a normal-guided solve (:mod:`pdcmap.completion.geometric`).
GEOMETRY = "geometry"
#: The geometry method and the network, per pixel (:mod:`pdcmap.completion.hybrid`).
HYBRID = "hybrid"
#: The geometry method corrected by a residual network (:mod:`pdcmap.completion.residual`).
RESIDUAL = "residual"
