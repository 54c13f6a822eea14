"""Training losses (DESIGN.md §2.3) as pure tensor functions plus a thin module.

Completion, over pixels with valid ground truth only (optionally with beta-NLL
weights, see :func:`gaussian_nll`)::

    L = mean_p [ (y_p - f(x_p))^2 / sigma_p^2 + log sigma_p^2 ]
      + lambda_BC   * mean_p | S(y)_p - E(f(x))_p |
      + lambda_SSIM * (1 - SSIM(y, f(x)))

(``mode: laplace`` replaces the first term by the Laplace NLL of the log depth,
:func:`laplace_log_nll`), where ``S`` is the normalised Sobel edge map of the ground
truth (kornia's Sobel magnitude divided by ``edge_rel_threshold * y`` and clipped to
[0, 1], so that a depth step of that relative size between neighbours is a full edge at
any range) and ``E`` the boundary-consistency network. Normals: ``1 - cos``; boundaries: class-weighted
cross-entropy.
"""

from __future__ import annotations

import kornia
import torch
import torch.nn.functional as F
from torch import nn

from pdcmap.completion.config import LossConfig

IGNORE_LABEL = 255  # boundary label of padded pixels


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over ``mask`` (0 when the mask is empty, keeping the graph)."""
    mask = mask.to(values.dtype)
    return (values * mask).sum() / mask.sum().clamp_min(1.0)


def valid_gt(depth_gt: torch.Tensor) -> torch.Tensor:
    """Boolean mask of finite, positive ground-truth depth."""
    return torch.isfinite(depth_gt) & (depth_gt > 0)


def gaussian_nll(pred: torch.Tensor, sigma: torch.Tensor, target: torch.Tensor,
                 mask: torch.Tensor, beta: float = 0.0) -> torch.Tensor:
    """``mean_mask[(target - pred)^2 / sigma^2 + log sigma^2]`` (sigma > 0, metres).

    All tensors ``(B, 1, H, W)``; ``mask`` selects the pixels (bool).

    ``beta`` > 0 reweights the gradient that reaches the depth (the loss value and the
    gradient that reaches sigma stay those of the plain NLL): the plain NLL scales the
    depth's gradient by ``1 / sigma^2``, so pixels the network finds hard (large sigma:
    the holes) hardly train the depth; with ``beta`` the depth sees the gradient of
    ``(target - pred)^2 / sg(sigma)^(2 - 2 beta)`` (``sg`` = no gradient), the mean part
    of beta-NLL (Seitzer et al. 2022); ``beta = 0.5`` weighs hole pixels like valid ones.
    Sigma's optimum (the pixel's expected squared error) is unchanged.
    """
    target = torch.where(mask, target, pred.detach())
    if not beta:
        nll = (target - pred) ** 2 / sigma**2 + 2.0 * torch.log(sigma)
        return _masked_mean(nll, mask)
    sigma_term = (target - pred.detach()) ** 2 / sigma**2 + 2.0 * torch.log(sigma)
    mean_term = (target - pred) ** 2 / sigma.detach() ** (2.0 - 2.0 * beta)
    return _masked_mean(sigma_term + (mean_term - mean_term.detach()), mask)


#: Smallest depth (m) taken into a logarithm.
_LOG_FLOOR_M = 1e-2
_SQRT2 = 2.0 ** 0.5


def laplace_log_nll(pred: torch.Tensor, sigma: torch.Tensor, target: torch.Tensor,
                    mask: torch.Tensor) -> torch.Tensor:
    """``mean_mask[|log pred - log target| / b + log b]`` with ``b = sigma / (sqrt(2) pred)``.

    The Laplace negative log-likelihood of the log depth (constants dropped): a
    heavy-tailed error law in relative terms, beside the paper's Gaussian in metres
    (:func:`gaussian_nll`). Errors of completions far beyond the sensor's range are
    large and rare: under the Gaussian such a pixel pulls the depth in proportion to
    its error and sets sigma by its square; under the Laplace every pixel pulls with
    the same force for its sigma whatever the size of its error, and sigma follows the
    mean absolute log error.

    Sigma keeps its meaning: ``sqrt(2) b`` is the standard deviation of the log depth,
    so ``sigma = sqrt(2) b pred`` is, to first order, the standard deviation of the
    depth in metres, and every consumer of sigma (fusion, calibration, metrics) reads
    it unchanged. Its optimum is ``sqrt(2) pred E|log pred - log target|``. ``b`` takes
    the depth without its gradient, so that sigma does not pull the depth.

    All tensors ``(B, 1, H, W)``: depth and sigma in metres (> 0), ``mask`` (bool)
    selects the pixels.
    """
    target = torch.where(mask, target, pred.detach())
    log_pred = torch.log(pred.clamp_min(_LOG_FLOOR_M))
    log_target = torch.log(target.clamp_min(_LOG_FLOOR_M))
    b = sigma / (_SQRT2 * pred.detach().clamp_min(_LOG_FLOOR_M))
    return _masked_mean((log_pred - log_target).abs() / b + torch.log(b), mask)


def squared_error(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over ``mask`` (the depth-only model's data term)."""
    target = torch.where(mask, target, pred.detach())
    return _masked_mean((target - pred) ** 2, mask)


def edge_target(depth_gt: torch.Tensor, mask: torch.Tensor,
                rel_threshold: float = 0.05) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised Sobel edge map of the ground truth and the pixels where it is defined.

    Parameters
    ----------
    depth_gt : Tensor, (B, 1, H, W)
        Metres.
    mask : Tensor of bool, (B, 1, H, W)
        Valid ground truth.
    rel_threshold : float
        Relative depth step per pixel that maps to edge strength 1.

    Returns
    -------
    target : Tensor, (B, 1, H, W)
        In [0, 1].
    defined : Tensor of bool, (B, 1, H, W)
        Pixels whose whole 3x3 neighbourhood has valid ground truth.
    """
    y = torch.where(mask, depth_gt, torch.zeros_like(depth_gt))
    magnitude = kornia.filters.sobel(y, normalized=True)
    target = (magnitude / (rel_threshold * y.clamp_min(1e-3))).clamp(0.0, 1.0)
    defined = -F.max_pool2d(-mask.float(), 3, stride=1, padding=1) > 0.5
    return target, defined


def boundary_consistency(edge_pred: torch.Tensor, target: torch.Tensor,
                         defined: torch.Tensor) -> torch.Tensor:
    """``mean | target - edge_pred |`` over ``defined``."""
    return _masked_mean((target - edge_pred).abs(), defined)


def masked_ssim_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                     window_size: int = 11, max_val: float = 1.0) -> torch.Tensor:
    """``1 - mean_mask SSIM(target, pred)`` on depth in metres (data range ``max_val``).

    Pixels without ground truth take the (detached) prediction in the target image so
    they add no false structure.
    """
    target = torch.where(mask, target, pred.detach())
    ssim = kornia.metrics.ssim(target, pred, window_size, max_val=max_val)
    return 1.0 - _masked_mean(ssim, mask)


def teacher_loss(depth: torch.Tensor, sigma: torch.Tensor, teacher_depth: torch.Tensor,
                 teacher_sigma: torch.Tensor) -> torch.Tensor:
    """Mean ``|log(depth / teacher_depth)| + |log(sigma / teacher_sigma)|`` over the pixels
    where the teacher's depth is > 0 (0 when there are none).

    Fine-tuning on a sequence's own hidden depth (``pdcmap adapt``) has no target where
    the sensor itself measured nothing; there the starting model (the teacher) holds
    what the synthetic training taught (beyond-range walls, glossy surfaces), and this
    term keeps the model close to it instead of letting it drift.
    """
    mask = teacher_depth > 0
    eps = 1e-6
    log_d = torch.log(depth.clamp_min(eps)) - torch.log(teacher_depth.clamp_min(eps))
    log_s = torch.log(sigma.clamp_min(eps)) - torch.log(teacher_sigma.clamp_min(eps))
    return _masked_mean(log_d.abs() + log_s.abs(), mask)


def normals_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``mean(1 - cos)`` between unit normals ``(B, 3, H, W)`` where the target is a unit
    vector (``(0, 0, 0)`` = no surface / padding)."""
    mask = target.norm(dim=1, keepdim=True) > 0.5
    cos = (F.normalize(pred, dim=1, eps=1e-6) * target).sum(dim=1, keepdim=True)
    return _masked_mean(1.0 - cos, mask)


def boundary_loss(logits: torch.Tensor, labels: torch.Tensor,
                  class_weights: torch.Tensor | None = None) -> torch.Tensor:
    """Weighted cross-entropy of ``(B, 3, H, W)`` logits against ``(B, H, W)`` labels in
    {0, 1, 2} (:data:`IGNORE_LABEL` = not counted)."""
    if class_weights is not None:
        class_weights = class_weights.to(device=logits.device, dtype=torch.float32)
    if not (labels != IGNORE_LABEL).any():
        return logits.sum() * 0.0
    return F.cross_entropy(logits.float(), labels.long(), weight=class_weights,
                           ignore_index=IGNORE_LABEL)


class CompletionLoss(nn.Module):
    """The completion loss of DESIGN.md §2.3 with its boundary-consistency network.

    Parameters
    ----------
    config : LossConfig
    bc_net : nn.Module
        Maps scaled predicted depth ``(B, 1, H, W)`` to an edge map in [0, 1].
    depth_norm_m : float
        Scaling of the depth fed to ``bc_net``.
    """

    def __init__(self, config: LossConfig, bc_net: nn.Module, depth_norm_m: float):
        super().__init__()
        self.config = config
        self.bc_net = bc_net
        self.depth_norm_m = depth_norm_m

    def forward(self, depth: torch.Tensor, sigma: torch.Tensor, depth_gt: torch.Tensor,
                teacher: tuple[torch.Tensor, torch.Tensor] | None = None
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Total loss and its parts (detached) for predictions ``(B, 1, H, W)``; with
        ``teacher`` (its depth and sigma, 0 where it gives none) also the teacher term."""
        cfg = self.config
        depth = depth.float()
        sigma = sigma.float()
        mask = valid_gt(depth_gt)
        gt = torch.where(mask, depth_gt, torch.zeros_like(depth_gt))
        if cfg.mode == "nll":
            data = gaussian_nll(depth, sigma, gt, mask, cfg.nll_beta)
        elif cfg.mode == "laplace":
            data = laplace_log_nll(depth, sigma, gt, mask)
        else:
            data = squared_error(depth, gt, mask)
        parts = {"data": data}
        total = data
        if cfg.lambda_bc > 0:
            target, defined = edge_target(gt, mask, cfg.edge_rel_threshold)
            edges = self.bc_net(depth / self.depth_norm_m).float()
            parts["bc"] = boundary_consistency(edges, target, defined)
            total = total + cfg.lambda_bc * parts["bc"]
        if cfg.lambda_ssim > 0:
            parts["ssim"] = masked_ssim_loss(depth, gt, mask, cfg.ssim_window)
            total = total + cfg.lambda_ssim * parts["ssim"]
        if teacher is not None and cfg.lambda_teacher > 0:
            parts["teacher"] = teacher_loss(depth, sigma, teacher[0].float(), teacher[1].float())
            total = total + cfg.lambda_teacher * parts["teacher"]
        with torch.no_grad():
            err = torch.where(mask, depth - gt, torch.zeros_like(gt))
            n = mask.sum().clamp_min(1)
            parts["rmse"] = torch.sqrt((err**2).sum() / n)
            parts["mae"] = err.abs().sum() / n
        return total, {k: v.detach() for k, v in parts.items()}
