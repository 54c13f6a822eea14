"""Losses: NLL prefers the true sigma, masks are respected, edge target, SSIM, aux losses."""

from __future__ import annotations

import math

import pytest
import torch

from completion_toy import one_thread  # noqa: F401
from pdcmap.completion.config import LossConfig
from pdcmap.completion.loss import (
    IGNORE_LABEL,
    CompletionLoss,
    boundary_loss,
    edge_target,
    gaussian_nll,
    laplace_log_nll,
    masked_ssim_loss,
    normals_loss,
    teacher_loss,
)
from pdcmap.completion.networks import BoundaryConsistencyNet

pytestmark = pytest.mark.usefixtures("one_thread")


def _scene(seed=0, h=32, w=40):
    g = torch.Generator().manual_seed(seed)
    gt = 2.0 + torch.rand(1, 1, h, w, generator=g)
    mask = torch.rand(1, 1, h, w, generator=g) > 0.2
    return gt, mask, g


def test_nll_is_lowest_at_the_true_sigma():
    gt, mask, g = _scene()
    true_sigma = 0.1
    pred = gt + true_sigma * torch.randn(gt.shape, generator=g)
    losses = {s: float(gaussian_nll(pred, torch.full_like(gt, s), gt, mask)) for s in (0.02, 0.05, 0.1, 0.2, 0.5)}
    assert min(losses, key=losses.get) == 0.1
    # Per-pixel: large sigma on the bad pixels beats a uniform sigma.
    err = torch.zeros_like(gt)
    err[..., :8] = 1.0
    pred = gt + err
    uniform = gaussian_nll(pred, torch.full_like(gt, err[mask].pow(2).mean().sqrt().item()), gt, mask)
    adaptive = gaussian_nll(pred, torch.where(err > 0, 1.0, 0.01) * torch.ones_like(gt), gt, mask)
    assert adaptive < uniform


def test_nll_ignores_pixels_without_ground_truth():
    gt, mask, g = _scene(1)
    pred = gt + 0.05 * torch.randn(gt.shape, generator=g)
    sigma = torch.full_like(gt, 0.05)
    base = gaussian_nll(pred, sigma, gt, mask)
    pred2, sigma2 = pred.clone(), sigma.clone()
    pred2[~mask] = 100.0
    sigma2[~mask] = 1e-3
    assert torch.allclose(gaussian_nll(pred2, sigma2, gt, mask), base)
    # ...and passes no gradient to them.
    p = pred.clone().requires_grad_(True)
    gaussian_nll(p, sigma, gt, mask).backward()
    assert torch.all(p.grad[~mask] == 0) and torch.any(p.grad[mask] != 0)


def test_edge_target_marks_depth_steps_not_slopes():
    h, w = 24, 32
    u = torch.arange(w, dtype=torch.float32).expand(h, w)
    slope = (2.0 + 0.004 * u)[None, None]  # 0.2 % per pixel
    step = torch.where(u < 16, 2.0, 3.0)[None, None]
    mask = torch.ones(1, 1, h, w, dtype=torch.bool)
    t_slope, defined = edge_target(slope, mask)
    t_step, _ = edge_target(step, mask)
    inner = defined.clone()
    assert t_slope[inner].max() < 0.2
    assert t_step[0, 0, 12, 15] == pytest.approx(1.0) and t_step[0, 0, 12, 5] < 0.02
    mask[..., 10, 10] = False
    _, defined = edge_target(step, mask)
    assert not defined[0, 0, 9:12, 9:12].any() and defined[0, 0, 5, 5]


def test_ssim_loss_zero_for_identical_and_masked():
    gt, mask, g = _scene(2)
    assert float(masked_ssim_loss(gt, gt, mask)) == pytest.approx(0.0, abs=1e-5)
    noisy = gt + 0.3 * torch.randn(gt.shape, generator=g)
    assert float(masked_ssim_loss(noisy, gt, mask)) > 0.1
    # Ground truth values outside the mask do not matter.
    gt2 = gt.clone()
    gt2[~mask] = 50.0
    assert torch.allclose(masked_ssim_loss(noisy, gt2, mask), masked_ssim_loss(noisy, gt, mask))


def test_completion_loss_total_and_modes():
    gt, mask, g = _scene(3)
    gt = torch.where(mask, gt, torch.zeros_like(gt))
    pred = gt + 0.1 * torch.randn(gt.shape, generator=g)
    sigma = torch.full_like(gt, 0.1)
    bc = BoundaryConsistencyNet(4)
    loss = CompletionLoss(LossConfig(), bc, 10.0)
    total, parts = loss(pred, sigma, gt)
    assert set(parts) >= {"data", "bc", "ssim", "rmse", "mae"}
    assert float(total.detach()) == pytest.approx(float(parts["data"] + parts["bc"] + parts["ssim"]), rel=1e-5)
    assert float(parts["rmse"]) == pytest.approx(0.1, rel=0.15)
    depth_only = CompletionLoss(LossConfig(mode="depth_only", lambda_bc=0, lambda_ssim=0), bc, 10.0)
    total, parts = depth_only(pred, sigma * 100, gt)  # sigma plays no role
    assert float(total.detach()) == pytest.approx(float(((pred - gt)[mask] ** 2).mean()), rel=1e-5)
    # The boundary-consistency term trains the edge network.
    total, _ = loss(pred, sigma, gt)
    total.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in bc.parameters())


def test_teacher_term_compares_log_depth_and_log_sigma_where_the_teacher_speaks():
    depth = torch.tensor([[[[2.0, 4.0], [1.0, 3.0]]]])
    sigma = torch.tensor([[[[0.5, 1.0], [0.1, 0.3]]]])
    teacher_depth = torch.tensor([[[[2.0, 2.0], [0.0, 0.0]]]])  # no target on the bottom row
    teacher_sigma = torch.tensor([[[[1.0, 1.0], [0.0, 0.0]]]])
    expected = (abs(math.log(0.5)) + abs(math.log(2.0)) + 0.0) / 2
    assert float(teacher_loss(depth, sigma, teacher_depth, teacher_sigma)) == pytest.approx(expected, rel=1e-6)
    assert float(teacher_loss(depth, sigma, torch.zeros_like(depth), torch.zeros_like(depth))) == 0.0
    # in the completion loss it is weighted by lambda_teacher, and only when given
    gt = torch.full_like(depth, 2.0)
    loss = CompletionLoss(LossConfig(lambda_bc=0, lambda_ssim=0, lambda_teacher=3.0), BoundaryConsistencyNet(4), 10.0)
    plain, parts = loss(depth, sigma, gt)
    total, parts_t = loss(depth, sigma, gt, (teacher_depth, teacher_sigma))
    assert "teacher" not in parts and float(parts_t["teacher"]) == pytest.approx(expected, rel=1e-6)
    assert float(total - plain) == pytest.approx(3.0 * expected, rel=1e-5)


def test_normals_and_boundary_losses():
    n = torch.zeros(1, 3, 4, 4)
    n[:, 2] = -1.0
    assert float(normals_loss(n, n)) == pytest.approx(0.0, abs=1e-6)
    assert float(normals_loss(-n, n)) == pytest.approx(2.0, abs=1e-6)
    target = n.clone()
    target[..., :2, :] = 0.0  # no surface there: ignored
    pred = n.clone()
    pred[..., :2, :] = -n[..., :2, :]
    assert float(normals_loss(pred, target)) == pytest.approx(0.0, abs=1e-6)

    labels = torch.zeros(1, 4, 4, dtype=torch.long)
    labels[0, 0, :] = 1
    good = torch.full((1, 3, 4, 4), -5.0)
    good[:, 0][labels == 0] = 5.0
    good[:, 1][labels == 1] = 5.0
    bad = good.flip(1)
    w = torch.tensor([1.0, 8.0, 4.0])
    assert boundary_loss(good, labels, w) < 0.01 < boundary_loss(bad, labels, w)
    labels_ignored = labels.clone()
    labels_ignored[0, 0, :] = IGNORE_LABEL
    assert boundary_loss(bad * 0 + good, labels_ignored, w) < 0.01
    assert float(boundary_loss(good, torch.full_like(labels, IGNORE_LABEL), w)) == 0.0


def test_beta_nll_rebalances_the_mean_gradient_but_not_the_optimal_sigma():
    gt = torch.zeros(1, 1, 1, 2)
    mask = torch.ones_like(gt, dtype=torch.bool)
    err = torch.tensor([0.01, 0.5]).view(1, 1, 1, 2)
    grads = {}
    for beta in (0.0, 0.5):
        pred = err.clone().requires_grad_(True)
        gaussian_nll(pred, err.clone(), gt, mask, beta=beta).backward()
        g = pred.grad.flatten().abs()
        grads[beta] = float(g[1] / g[0])
        # The stationary point in sigma is still the absolute error.
        for s0, sign in ((err.clone(), 0), (err * 0.5, -1), (err * 2.0, 1)):
            sigma = s0.clone().requires_grad_(True)
            gaussian_nll(err, sigma, gt, mask, beta=beta).backward()
            if sign == 0:
                assert sigma.grad.abs().max() < 1e-4
            else:
                assert torch.all(torch.sign(sigma.grad) == sign)
    # Loss value and sigma's gradient are the plain NLL's for any beta.
    sig0, sig5 = err.clone().mul(1.5).requires_grad_(True), err.clone().mul(1.5).requires_grad_(True)
    v0, v5 = gaussian_nll(err, sig0, gt, mask), gaussian_nll(err, sig5, gt, mask, beta=0.5)
    (v0 + v5).backward()
    assert float(v0.detach()) == pytest.approx(float(v5.detach()))
    torch.testing.assert_close(sig0.grad, sig5.grad)
    assert grads[0.0] == pytest.approx(0.02, rel=1e-3)  # the hard pixel barely trains
    assert grads[0.5] == pytest.approx(1.0, rel=1e-3)


def test_laplace_log_nll_is_lowest_at_the_mean_absolute_log_error_and_keeps_sigma_in_metres():
    # Errors of a fixed relative size: the optimal sigma is sqrt(2) * depth * E|log error|,
    # the Laplace law's standard deviation in metres, at near and far pixels alike.
    gt = torch.tensor([1.0, 2.0, 8.0, 16.0]).view(1, 1, 1, 4)
    mask = torch.ones_like(gt, dtype=torch.bool)
    pred = gt * math.exp(0.1)
    best = math.sqrt(2.0) * pred * 0.1
    loss_at = {k: float(laplace_log_nll(pred, best * k, gt, mask)) for k in (0.5, 0.8, 1.0, 1.25, 2.0)}
    assert min(loss_at, key=loss_at.get) == 1.0
    sigma = best.clone().requires_grad_(True)
    laplace_log_nll(pred, sigma, gt, mask).backward()
    assert sigma.grad.abs().max() < 1e-5
    # The value is the closed form |e| / b + log b with b = sigma / (sqrt(2) pred).
    s = torch.full_like(gt, 0.3)
    b = s / (math.sqrt(2.0) * pred)
    assert float(laplace_log_nll(pred, s, gt, mask)) == pytest.approx(float((0.1 / b + torch.log(b)).mean()), rel=1e-5)


def test_laplace_log_nll_pulls_gross_errors_less_than_the_gaussian_and_passes_no_gradient_to_sigma_from_depth():
    gt = torch.tensor([4.0, 4.0]).view(1, 1, 1, 2)
    mask = torch.ones_like(gt, dtype=torch.bool)
    pred = torch.tensor([4.4, 12.0]).view(1, 1, 1, 2)  # 10 % over, and three times too far
    sigma = torch.full_like(gt, 1.0)
    grads = {}
    for name, fn in (("gauss", lambda p: gaussian_nll(p, sigma, gt, mask)),
                     ("laplace", lambda p: laplace_log_nll(p, sigma, gt, mask))):
        p = pred.clone().requires_grad_(True)
        fn(p).backward()
        g = p.grad.flatten()
        assert torch.all(g > 0)  # both pull the overshoots back
        grads[name] = float(g[1] / g[0])
    assert grads["gauss"] == pytest.approx(20.0, rel=1e-4)  # the gross error pulls 20x harder
    assert grads["laplace"] == pytest.approx(1.0, rel=1e-5)  # the Laplace pulls it no harder than the small one
    # Pixels without ground truth play no part.
    mask2 = torch.tensor([True, False]).view(1, 1, 1, 2)
    p = pred.clone().requires_grad_(True)
    v = laplace_log_nll(p, sigma, gt, mask2)
    v.backward()
    assert float(p.grad.flatten()[1]) == 0.0
    assert float(v.detach()) == pytest.approx(float(laplace_log_nll(pred[..., :1], sigma[..., :1], gt[..., :1],
                                                           mask2[..., :1])), rel=1e-6)


def test_completion_loss_laplace_mode_and_its_config():
    gt, mask, g = _scene(4)
    gt = torch.where(mask, gt, torch.zeros_like(gt))
    pred = gt * torch.exp(0.05 * torch.randn(gt.shape, generator=g))
    sigma = torch.full_like(gt, 0.2)
    bc = BoundaryConsistencyNet(4)
    total, parts = CompletionLoss(LossConfig(mode="laplace", lambda_bc=0, lambda_ssim=0), bc, 10.0)(pred, sigma, gt)
    assert float(total.detach()) == pytest.approx(float(laplace_log_nll(pred, sigma, gt, mask)), rel=1e-5)
    with pytest.raises(ValueError, match="nll_beta"):
        LossConfig(mode="laplace", nll_beta=0.5)
    with pytest.raises(ValueError, match="loss mode"):
        LossConfig(mode="cauchy")
