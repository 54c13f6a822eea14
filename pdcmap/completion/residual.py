"""Residual completion: the ``geometry`` method, corrected by a small learned network.

The method ``residual`` (:class:`ResidualCompletion`) runs the geometry-first completion
(:class:`~pdcmap.completion.geometric.GeometryCompletion`: room planes, the Zhang &
Funkhouser solve, the room-shell cap) and feeds its depth, sigma and per-pixel rule to a
U-Net (:class:`~pdcmap.completion.networks.ResidualNet`) together with RGB, the raw depth
and the nearest-measurement fill (:func:`residual_features`). The network predicts a
correction of the geometry in log depth and the scale of the remaining error; every
depth it sees is relative to the frame's own median or far depth, so it learns
corrections, not a scene scale. Measured pixels keep their raw depth.

Sigma on hole pixels is the standard deviation of the predicted error law in log depth
(``sqrt(2) b`` for the Laplace likelihood, ``b`` for the Gaussian) times the depth; on
measured pixels the geometry's sensor sigma.

The network is trained by :func:`pdcmap.completion.train_residual.train_residual`
(``pdcmap train-residual``). Results: the model card (``pdcmap/models/residual.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
import cv2
import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage

from pdcmap.completion.baselines import check_depth_input
from pdcmap.completion.checkpoint import base_metadata, check_format, plain, read_torch_file, save_checkpoint
from pdcmap.completion.geometric import FREE, GeometryCompletion, GeometryConfig, GeometryResult
from pdcmap.completion.inputs import RESIDUAL_CHANNELS, scaled_size
from pdcmap.completion.names import RESIDUAL  # noqa: F401  (re-exported: the method's name)
from pdcmap.completion.networks import ResidualNet
from pdcmap.config import from_dict, to_dict
from pdcmap.data.frame import Intrinsics
from pdcmap.errors import CheckpointError, ConfigError

FORMAT = "pdcmap-residual"
VERSION = 1
LIKELIHOODS = ("laplace", "gaussian")
#: The shipped residual model.
DEFAULT_RESIDUAL_CHECKPOINT = Path(__file__).resolve().parent.parent / "models" / "residual.pt"

_RULES = tuple(range(1, FREE + 1))  # thin, room plane, end wall, facing wall, free
_MIN_DEPTH = 1e-2  # m; floor of every depth before a log


@dataclass(frozen=True)
class ResidualModelConfig:
    """Architecture of :class:`~pdcmap.completion.networks.ResidualNet`.

    Attributes
    ----------
    width : int
        Base width of the U-Net.
    levels : int
        Its 2x downsamplings (frames are padded to a multiple of ``2 ** levels``).
    r_max : float
        Largest log-depth correction (a factor ``exp(r_max)`` either way).
    likelihood : str
        ``laplace`` (heavy-tailed) or ``gaussian``: the error law of log depth the
        network was trained with, which fixes how its scale becomes sigma.
    image_width : int
        Width (pixels) frames are scaled to before the network (aspect kept).
    rim : bool
        Feed the network each hole's rim depth relative to the far depth
        (:func:`rim_depth`), one more input channel.
    causes : bool
        Model the hole's cause (beyond range or not) with one correction per cause
        (:class:`~pdcmap.completion.networks.ResidualNet`); trained on frames whose holes
        have known causes (synthetic ones; the range-cut variant's hidden pixels).
    """

    width: int = 8
    levels: int = 4
    r_max: float = 2.0
    likelihood: str = "laplace"
    image_width: int = 320
    causes: bool = False
    rim: bool = False

    def __post_init__(self) -> None:
        if self.width < 1 or self.levels < 1 or self.image_width < 2 ** self.levels:
            raise ValueError(f"width, levels and image_width must be positive (image_width >= 2**levels), "
                             f"got {self.width}, {self.levels}, {self.image_width}")
        if not self.r_max > 0:
            raise ValueError(f"r_max must be positive, got {self.r_max}")
        if self.likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {self.likelihood!r}")

    def build(self) -> ResidualNet:
        """A fresh network of this architecture."""
        return ResidualNet(self.width, self.levels, self.r_max, causes=self.causes,
                           sigma_per_scale=self.sigma_per_scale, extra_channels=int(self.rim))

    @property
    def sigma_per_scale(self) -> float:
        """Standard deviation of the error law per unit of its scale ``b``."""
        return math.sqrt(2.0) if self.likelihood == "laplace" else 1.0


def nearest_fill(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's nearest measured depth and its distance (pixels) to it.

    Parameters
    ----------
    depth : ndarray, (H, W)
        Depth in metres, 0 = no measurement (at least one pixel measured).

    Returns
    -------
    nearest : ndarray, (H, W) float32
    distance_px : ndarray, (H, W) float32
    """
    valid = depth > 0
    distance, (rows, cols) = ndimage.distance_transform_edt(~valid, return_indices=True)
    return depth[rows, cols].astype(np.float32), distance.astype(np.float32)


def rim_depth(depth: np.ndarray) -> np.ndarray:
    """Per hole pixel, the largest measured depth on the rim of its hole (m).

    A hole's rim is the measured pixels 8-adjacent to it. A hole whose surfaces lie beyond
    the sensor's range must have a rim that reaches out to near that range (the surfaces
    around it recede into it), unless near objects frame it all round; a hole ringed by
    near measurements is a hole *on* a near surface. 0 on measured pixels and on holes
    without a measured rim.

    Parameters
    ----------
    depth : ndarray, (H, W)
        Raw depth in metres, 0 = no measurement.

    Returns
    -------
    ndarray, (H, W) float32
    """
    depth = np.asarray(depth, np.float32)
    holes = depth <= 0
    labels, n = ndimage.label(holes, structure=np.ones((3, 3), bool))
    if n == 0:
        return np.zeros(depth.shape, np.float32)
    # each measured pixel next to a hole takes that hole's label (the largest label where
    # two holes meet it: a pixel between two holes counts for one of them)
    grown = ndimage.grey_dilation(labels, size=(3, 3))
    rim = ~holes & (grown > 0)
    per_hole = ndimage.maximum(depth, labels=np.where(rim, grown, 0), index=np.arange(1, n + 1))
    table = np.concatenate([[0.0], np.nan_to_num(np.asarray(per_hole, np.float64))]).astype(np.float32)
    return table[labels]


def residual_features(rgb: np.ndarray, depth: np.ndarray, geometry_depth: np.ndarray,
                      geometry_sigma: np.ndarray, provenance: np.ndarray, rim: bool = False) -> np.ndarray:
    """The residual network's input at one resolution (layout: :mod:`pdcmap.completion.inputs`).

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) uint8
    depth : ndarray, (H, W)
        Raw depth in metres, 0 = no measurement.
    geometry_depth, geometry_sigma : ndarray, (H, W)
        The geometry method's completed depth and sigma (metres).
    provenance : ndarray, (H, W) int
        The geometry's rule per pixel (:data:`~pdcmap.completion.geometric.PROVENANCE_NAMES`).
    rim : bool
        Append the channel ``log(rim depth / far depth)`` on hole pixels
        (:func:`rim_depth`; 0 elsewhere).

    Returns
    -------
    ndarray, (RESIDUAL_CHANNELS + rim, H, W) float32
    """
    depth = np.asarray(depth, np.float32)
    valid = depth > 0
    if valid.any():
        median = float(np.median(depth[valid]))
        far = float(np.percentile(depth[valid], 99))
        nearest, distance = nearest_fill(depth)
    else:
        median = far = 1.0
        nearest, distance = np.ones_like(depth), np.full(depth.shape, 1e3, np.float32)
    geo = np.maximum(np.asarray(geometry_depth, np.float32), _MIN_DEPTH)
    nearest = np.maximum(nearest, _MIN_DEPTH)
    x = np.zeros((RESIDUAL_CHANNELS + int(rim), *depth.shape), np.float32)
    x[0:3] = np.asarray(rgb, np.float32).transpose(2, 0, 1) / 255.0
    x[3] = valid
    x[4] = np.where(valid, np.log(np.maximum(depth, _MIN_DEPTH) / median), 0.0)
    x[5] = np.log(geo / median)
    x[6] = np.log(nearest / median)
    x[7] = np.log(geo / nearest)
    with np.errstate(invalid="ignore", over="ignore"):
        x[8] = np.clip(np.nan_to_num(np.asarray(geometry_sigma, np.float32) / geo, nan=3.0, posinf=3.0), 0.0, 3.0)
    x[9] = np.minimum(distance / 32.0, 4.0)
    for k, rule in enumerate(_RULES):
        x[10 + k] = provenance == rule
    x[15] = np.log(geo / far)
    x[16] = np.log(nearest / far)
    if rim:
        ring = rim_depth(depth)
        x[17] = np.where(ring > 0, np.log(np.maximum(ring, _MIN_DEPTH) / far), 0.0)
    return x


def _resize(image: np.ndarray, size: tuple[int, int], area: bool = False) -> np.ndarray:
    """``image`` at ``(h, w)``: nearest neighbour (depth, codes) or area means (RGB)."""
    h, w = size
    if image.shape[:2] == (h, w):
        return image
    interpolation = cv2.INTER_AREA if area else cv2.INTER_NEAREST
    return cv2.resize(image, (w, h), interpolation=interpolation)


def save_residual_model(path: str | Path, net: ResidualNet, config: ResidualModelConfig,
                        metadata: dict | None = None) -> Path:
    """Write a residual model (weights + architecture + metadata) atomically."""
    path = Path(path)
    ckpt = {"format": FORMAT, "version": VERSION, "config": to_dict(config),
            "weights": {k: v.detach().to("cpu", copy=True) for k, v in net.state_dict().items()},
            "metadata": plain({**base_metadata(), **(metadata or {})})}
    return save_checkpoint(path, ckpt)


def load_residual_model(path: str | Path | None = None) -> tuple[ResidualNet, ResidualModelConfig, dict]:
    """Read a residual model written by :func:`save_residual_model`.

    Parameters
    ----------
    path : str or Path, optional
        The shipped model (:data:`DEFAULT_RESIDUAL_CHECKPOINT`) when None.

    Returns
    -------
    net : ResidualNet (eval mode), config : ResidualModelConfig, metadata : dict

    Raises
    ------
    CheckpointError
        Missing, truncated or corrupt file, not a residual model, unknown version, or
        weights that do not fit the architecture it records.
    """
    path = Path(DEFAULT_RESIDUAL_CHECKPOINT if path is None else path)
    ckpt = read_torch_file(path, "residual model")
    check_format(ckpt, path, FORMAT, VERSION, "residual model", "pdcmap train-residual")
    try:
        config = from_dict(ResidualModelConfig, ckpt.get("config"), where=str(path))
    except (ConfigError, ValueError, TypeError) as exc:
        raise CheckpointError(path, f"invalid model configuration: {exc}") from None
    net = config.build()
    try:
        net.load_state_dict(ckpt.get("weights") or {})
    except RuntimeError as exc:
        raise CheckpointError(path, f"weights do not fit the recorded architecture ({str(exc).splitlines()[0]})") from None
    return net.eval(), config, dict(ckpt.get("metadata") or {})


class ResidualCompletion:
    """The ``residual`` completion method (module docstring); needs intrinsics and pose.

    Parameters
    ----------
    net : ResidualNet
    config : ResidualModelConfig
    geometry : GeometryCompletion, optional
        The geometry method it corrects (default settings when None).
    source : str or Path, optional
        Where the model came from (named in ``repr``).
    """

    name = RESIDUAL
    #: :func:`pdcmap.completion.methods.complete_many` passes ``intrinsics=`` and ``T_WC=``.
    needs_geometry = True

    def __init__(self, net: ResidualNet, config: ResidualModelConfig, geometry: GeometryCompletion | None = None,
                 source: str | Path | None = None):
        self.net = net.eval()
        self.config = config
        self.geometry = geometry if geometry is not None else GeometryCompletion()
        self.source = source

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None) -> "ResidualCompletion":
        """The method with the model of ``path`` (the shipped one when None), correcting
        the geometry its training prepared samples with (``train_config.geometry`` in the
        model's metadata; the geometry's defaults for a model without one)."""
        net, config, metadata = load_residual_model(path)
        where = path if path is not None else DEFAULT_RESIDUAL_CHECKPOINT
        stored = (metadata.get("train_config") or {}).get("geometry")
        geometry = GeometryCompletion(from_dict(GeometryConfig, stored, where=str(where))) if stored else None
        return cls(net, config, geometry, source=where)

    def complete(self, rgb: np.ndarray, depth: np.ndarray, intrinsics: Intrinsics | tuple | None = None,
                 T_WC: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Complete one depth image: ``(depth_completed, sigma)``, each (H, W) float32.

        Parameters as :meth:`GeometryCompletion.complete
        <pdcmap.completion.geometric.GeometryCompletion.complete>` (RGB is required).
        """
        if rgb is None:
            raise ValueError("the residual completion needs the colour image")
        depth = check_depth_input(rgb, depth)
        result = self.geometry.complete_detailed(rgb, depth, intrinsics, T_WC)
        return self.correct(rgb, depth, result)

    def correct(self, rgb: np.ndarray, depth: np.ndarray, result: GeometryResult) -> tuple[np.ndarray, np.ndarray]:
        """The network's correction of a geometry completion ``result`` of ``(rgb, depth)``."""
        depth = check_depth_input(rgb, depth)
        valid = depth > 0
        if not valid.any():
            return result.depth, result.sigma
        h, w = depth.shape
        size = scaled_size(h, w, self.config.image_width)
        x = residual_features(_resize(np.asarray(rgb, np.uint8), size, area=True), _resize(depth, size),
                              _resize(result.depth, size), _resize(result.sigma, size),
                              _resize(result.provenance, size), rim=self.config.rim)
        r, b = run_residual_net(self.net, torch.from_numpy(x)[None])
        if (h, w) != size:
            r = F.interpolate(r, size=(h, w), mode="bilinear", align_corners=False)
            b = F.interpolate(b, size=(h, w), mode="bilinear", align_corners=False)
        geo = np.maximum(result.depth.astype(np.float32), _MIN_DEPTH)
        z_hole = geo * np.exp(r[0, 0].numpy())
        sigma_hole = z_hole * b[0, 0].numpy() * self.config.sigma_per_scale
        z = np.where(valid, depth, z_hole).astype(np.float32)
        sigma = np.where(valid, result.sigma, sigma_hole).astype(np.float32)
        return z, sigma

    def __repr__(self) -> str:
        return f"ResidualCompletion({self.config}, source={self.source})"


def run_residual_net(net: ResidualNet, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``net`` on features ``(B, C, H, W)`` of any size (padded to its multiple, cropped back)."""
    h, w = x.shape[-2:]
    multiple = 2 ** len(net.net.up)
    ph, pw = (-h) % multiple, (-w) % multiple
    with torch.no_grad():
        r, b = net(F.pad(x, (0, pw, 0, ph), mode="replicate").contiguous(memory_format=torch.channels_last))
    return r[..., :h, :w].float(), b[..., :h, :w].float()
