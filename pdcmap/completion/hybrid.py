"""Hybrid completion: geometry where measurements support it, the network where it guesses.

The method ``hybrid`` (:class:`HybridCompletion`) runs both the ``geometry`` method
(:class:`~pdcmap.completion.geometric.GeometryCompletion`) and the network on a frame and
takes, per hole pixel, the estimate whose mechanism applies there (:func:`hybrid_sources`),
from the rule that filled the pixel in the geometry method
(:attr:`~pdcmap.completion.geometric.GeometryResult.provenance`):

- a thin hole (the nearest measurement) or a room plane grown into the hole from the
  measured pixels on its rim: the geometry's depth (it rests on measurements);
- the end wall inferred where the grown floor ends (a surface no pixel measured): the
  geometry's depth where the network does not contradict it (the two depths within
  ``consistency`` x the sigma of their difference, ``sqrt(sigma_g^2 + sigma_n^2)``), else
  the network's (a hole on an object in front of that wall);
- a wall assumed to face the camera, or no plane at all (the geometry guessed): the
  network's depth.

Sigma (:func:`hybrid_sigma`): the chosen source's sigma (the network's at least the
geometry's, which knows how wide the room is there), widened by the disagreement ``d``
of the two estimates: ``sqrt(s^2 + (w d)^2)`` with ``w = s^2 / (s^2 + s_other^2)``, the
share of ``d`` that two independent estimates with these sigmas put on the chosen one.
Nothing is fitted.

Settings and results: the model card (``pdcmap/models/default.md``, "Hybrid completion").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pdcmap.completion.baselines import check_depth_input
from pdcmap.completion.geometric import (END_WALL, FACING_WALL, FREE, MEASURED, ROOM_PLANE, THIN,
                                         GeometryCompletion, GeometryResult)
from pdcmap.completion.names import HYBRID
from pdcmap.data.frame import Intrinsics
from pdcmap.errors import ConfigError

#: Source codes (:attr:`HybridResult.source`): whose depth a pixel took.
SOURCE_MEASURED = 0  #: the raw measurement
SOURCE_GEOMETRY = 1  #: the geometry method
SOURCE_NETWORK = 2  #: the network
SOURCE_NAMES: dict[int, str] = {SOURCE_MEASURED: "measured", SOURCE_GEOMETRY: "geometry", SOURCE_NETWORK: "network"}

_PROVENANCES = (MEASURED, THIN, ROOM_PLANE, END_WALL, FACING_WALL, FREE)


def consistent(z_a: np.ndarray, sigma_a: np.ndarray, z_b: np.ndarray, sigma_b: np.ndarray,
               k: float = 2.0) -> np.ndarray:
    """Where two independent estimates agree: ``|z_a - z_b| <= k sqrt(sigma_a^2 + sigma_b^2)``."""
    za, zb = np.asarray(z_a, np.float64), np.asarray(z_b, np.float64)
    sa, sb = np.asarray(sigma_a, np.float64), np.asarray(sigma_b, np.float64)
    with np.errstate(invalid="ignore"):
        return np.abs(za - zb) <= k * np.sqrt(sa**2 + sb**2)


def hybrid_sources(provenance: np.ndarray, agree: np.ndarray | None = None,
                   supported: tuple[int, ...] = (THIN, ROOM_PLANE),
                   inferred: tuple[int, ...] = (END_WALL,)) -> np.ndarray:
    """Which estimate each pixel takes, from the geometry method's provenance.

    Parameters
    ----------
    provenance : ndarray, (H, W) int
        :attr:`~pdcmap.completion.geometric.GeometryResult.provenance`.
    agree : ndarray, (H, W) bool, optional
        Where the network does not contradict the geometry (:func:`consistent`); None:
        nowhere (an inferred surface then always yields to the network).
    supported : tuple of int
        Provenance codes whose geometry depth rests on measurements: always the geometry.
    inferred : tuple of int
        Codes of a surface inferred but never measured: the geometry where ``agree``.
        Every other hole code takes the network.

    Returns
    -------
    ndarray, (H, W) int8
        :data:`SOURCE_MEASURED`, :data:`SOURCE_GEOMETRY` or :data:`SOURCE_NETWORK`.

    Raises
    ------
    ValueError
        An unknown provenance code, or ``agree`` of another shape.
    """
    provenance = np.asarray(provenance)
    unknown = np.setdiff1d(np.unique(provenance), _PROVENANCES)
    if unknown.size:
        raise ValueError(f"unknown provenance code(s) {unknown.tolist()}; known: {list(_PROVENANCES)}")
    if agree is not None and np.shape(agree) != provenance.shape:
        raise ValueError(f"agree is {np.shape(agree)} but the provenance {provenance.shape}")
    source = np.full(provenance.shape, SOURCE_NETWORK, dtype=np.int8)
    source[np.isin(provenance, supported)] = SOURCE_GEOMETRY
    if agree is not None:
        source[np.isin(provenance, inferred) & np.asarray(agree, dtype=bool)] = SOURCE_GEOMETRY
    source[provenance == MEASURED] = SOURCE_MEASURED
    return source


def hybrid_sigma(source: np.ndarray, sigma_geometry: np.ndarray, sigma_network: np.ndarray,
                 z_geometry: np.ndarray, z_network: np.ndarray) -> np.ndarray:
    """Sigma of the hybrid's depth (module docstring), float32.

    On a hole pixel ``s`` is the chosen source's sigma (a network pixel's at least the
    geometry's), ``s_other`` the other's, and ``sigma = sqrt(s^2 + (w d)^2)`` with ``d =
    |z_geometry - z_network|`` and ``w = s^2 / (s^2 + s_other^2)``. Measured pixels keep
    the geometry's (sensor) sigma.
    """
    source = np.asarray(source)
    sg = np.asarray(sigma_geometry, np.float64)
    sn = np.asarray(sigma_network, np.float64)
    net = source == SOURCE_NETWORK
    own = np.where(net, np.maximum(sn, sg), sg)
    other = np.where(net, sg, sn)
    d = np.abs(np.asarray(z_geometry, np.float64) - np.asarray(z_network, np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(own > 0, own**2 / (own**2 + other**2), 0.0)
        sigma = np.sqrt(own**2 + (w * d) ** 2)
    sigma = np.where(np.isfinite(sigma), sigma, own)
    return np.where(source == SOURCE_MEASURED, sg, sigma).astype(np.float32)


@dataclass
class HybridConfig:
    """Settings of :class:`HybridCompletion`.

    Attributes
    ----------
    supported, inferred : tuple of int
        :func:`hybrid_sources`.
    consistency : float
        An inferred surface is taken where the network's depth lies within this many
        sigmas of the difference (:func:`consistent`; 2: the usual 95 % test).
    """

    supported: tuple[int, ...] = (THIN, ROOM_PLANE)
    inferred: tuple[int, ...] = (END_WALL,)
    consistency: float = 2.0


@dataclass(frozen=True)
class HybridResult:
    """A hybrid completion with the source of each pixel.

    Attributes
    ----------
    depth, sigma : ndarray, (H, W) float32
    source : ndarray, (H, W) int8
        :data:`SOURCE_MEASURED`, :data:`SOURCE_GEOMETRY` or :data:`SOURCE_NETWORK`
        (names in :data:`SOURCE_NAMES`).
    geometry : GeometryResult
        The geometry method's result (its provenance included).
    network_depth, network_sigma : ndarray, (H, W) float32
    """

    depth: np.ndarray
    sigma: np.ndarray
    source: np.ndarray
    geometry: GeometryResult
    network_depth: np.ndarray
    network_sigma: np.ndarray


class HybridCompletion:
    """The ``hybrid`` completion method (module docstring); needs intrinsics and pose.

    Parameters
    ----------
    network : Completer
        ``complete(rgb, depth) -> (depth, sigma)``: the network
        (:class:`~pdcmap.completion.pipeline.CompletionPipeline`).
    geometry : GeometryCompletion, optional
    config : HybridConfig, optional
    """

    name = HYBRID
    #: :func:`pdcmap.completion.methods.complete_many` passes ``intrinsics=`` and ``T_WC=``.
    needs_geometry = True

    def __init__(self, network: Any, geometry: GeometryCompletion | None = None, config: HybridConfig | None = None):
        if not callable(getattr(network, "complete", None)):
            raise ConfigError("the hybrid method needs a network with complete(rgb, depth); got "
                              f"{type(network).__name__}")
        self.network = network
        self.geometry = geometry if geometry is not None else GeometryCompletion()
        self.config = config if config is not None else HybridConfig()

    def complete(self, rgb: np.ndarray | None, depth: np.ndarray, intrinsics: Intrinsics | tuple | None = None,
                 T_WC: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Complete one depth image: ``(depth_completed, sigma)``, (H, W) float32.

        Parameters and errors as
        :meth:`~pdcmap.completion.geometric.GeometryCompletion.complete` (this method
        needs ``intrinsics`` and ``T_WC`` too; a :class:`~pdcmap.errors.ConfigError`
        without them).
        """
        result = self.complete_detailed(rgb, depth, intrinsics, T_WC)
        return result.depth, result.sigma

    def complete_detailed(self, rgb: np.ndarray | None, depth: np.ndarray,
                          intrinsics: Intrinsics | tuple | None = None,
                          T_WC: np.ndarray | None = None) -> HybridResult:
        """:meth:`complete`, with each pixel's source (:class:`HybridResult`)."""
        if intrinsics is None or T_WC is None:
            missing = " and ".join(n for n, v in (("intrinsics", intrinsics), ("T_WC", T_WC)) if v is None)
            raise ConfigError(f"the completion method {HYBRID!r} needs the frame's {missing} (camera "
                              f"intrinsics and camera-to-world pose); pass them as keyword arguments")
        depth = check_depth_input(rgb, depth)
        geo = self.geometry.complete_detailed(rgb, depth, intrinsics, T_WC)
        zn, sn = self.network.complete(rgb, depth)
        zn = np.asarray(zn, dtype=np.float32)
        sn = np.asarray(sn, dtype=np.float32)
        if zn.shape != depth.shape or sn.shape != depth.shape:
            raise ValueError(f"the network returned {zn.shape} depth and {sn.shape} sigma for a {depth.shape} frame")
        cfg = self.config
        agree = consistent(geo.depth, geo.sigma, zn, sn, cfg.consistency)
        source = hybrid_sources(geo.provenance, agree, cfg.supported, cfg.inferred)
        z = np.select([source == SOURCE_MEASURED, source == SOURCE_GEOMETRY], [depth, geo.depth], zn)
        sigma = hybrid_sigma(source, geo.sigma, sn, geo.depth, zn)
        if not (depth > 0).any():  # nothing measured: the network alone
            sigma = sn
        return HybridResult(depth=z.astype(np.float32), sigma=sigma, source=source, geometry=geo, network_depth=zn,
                            network_sigma=sn)

    def __repr__(self) -> str:
        return f"HybridCompletion({self.config})"
