"""Torch SSIM (Gaussian window 11, σ 1.5, data range 1, c1 = 1e-4, c2 = 9e-4, "valid"
filtering, as pytorch_msssim) for the training loss. Reported metrics (SSIM, RMSE, MAE, PSNR)
come from :mod:`deepao.engine.metrics`, the same definition in numpy; a test keeps the two equal."""

from __future__ import annotations

import functools

import numpy as np
import torch
import torch.nn.functional as F

WIN, SIGMA, C1, C2 = 11, 1.5, 1e-4, 9e-4
MATMUL_MAX_SIDE = 512


def _gauss(dtype=torch.float32, device=None):
    x = torch.arange(WIN, dtype=torch.float64) - WIN // 2
    g = torch.exp(-(x ** 2) / (2 * SIGMA ** 2))
    return (g / g.sum()).to(dtype=dtype, device=device)


@functools.lru_cache(maxsize=16)
def _band(n: int, dtype: torch.dtype, device) -> torch.Tensor:
    """(n, n − WIN + 1) matrix whose column j holds the window at rows j … j + WIN − 1
    (built once per size: every training step filters the same crop size ten times)."""
    g = _gauss(dtype, device)
    m = torch.zeros(n, n - WIN + 1, dtype=dtype, device=device)
    idx = torch.arange(n - WIN + 1, device=device)
    for k in range(WIN):
        m[idx + k, idx] = g[k]
    return m


def _filter(x, g):
    """Separable "valid" Gaussian filtering of (N,C,H,W) as two matrix products.

    The same sums as a depthwise ``conv2d`` with the 11-tap window (equal to float rounding),
    but CPU convolution kernels are slow for one channel, above all in the backward pass:
    as matrix products the training loss (128² crops) costs ~4× less on this machine. The
    products grow with the image side (a band matrix is dense), so sides above
    ``MATMUL_MAX_SIDE`` take the convolutions."""
    h, w = x.shape[-2:]
    if max(h, w) <= MATMUL_MAX_SIDE:
        return _band(h, x.dtype, x.device).t() @ (x @ _band(w, x.dtype, x.device))
    c = x.shape[1]
    x = F.conv2d(x, g.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    return F.conv2d(x, g.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)


def ssim_map(x: torch.Tensor, y: torch.Tensor, y_noise: torch.Tensor | None = None) \
        -> torch.Tensor:
    """Per-pixel SSIM of (N,1,H,W) images in [0,1] (valid region: (H-10)×(W-10)).

    ``y_noise``: (N,1,H,W) variance of independent per-pixel noise in ``y`` (a Monte Carlo
    ground truth's): its share of y's windowed variance, (1 − Σw²) × the windowed mean of
    ``y_noise`` for window weights w, is taken out (down to 0), so the score estimates SSIM to
    the noise-free y. Means and the covariance with x need no correction (noise independent of x
    adds nothing to them on average)."""
    if min(x.shape[-2:]) < WIN:
        raise ValueError(f"SSIM needs images of at least {WIN}×{WIN}, got {tuple(x.shape[-2:])}")
    g = _gauss(x.dtype, x.device)
    mx, my = _filter(x, g), _filter(y, g)
    sxx = _filter(x * x, g) - mx * mx
    syy = _filter(y * y, g) - my * my
    if y_noise is not None:
        w2 = (g * g).sum() ** 2             # Σw² of the separable 2-D window (no host sync)
        syy = torch.clamp(syy - (1.0 - w2) * _filter(y_noise, g), min=0.0)
    sxy = _filter(x * y, g) - mx * my
    cs = (2 * sxy + C2) / (sxx + syy + C2)
    return ((2 * mx * my + C1) / (mx * mx + my * my + C1)) * cs


def ssim(x: torch.Tensor, y: torch.Tensor, y_noise: torch.Tensor | None = None) -> torch.Tensor:
    """SSIM per image, (N,) (``y_noise``: as :func:`ssim_map`)."""
    return ssim_map(x, y, y_noise).flatten(1).mean(1)


def gt_noise_variance(target: torch.Tensor, gt_noise: float) -> torch.Tensor:
    """The per-pixel noise variance of a Monte Carlo AO ground truth, modelled as
    ``gt_noise`` × AO (1 − AO): zero where a pixel is fully open or closed, largest at 0.5 (a
    binomial's shape; a stratified estimator's coefficient is below the binomial 1/rays, so it
    is measured: ``training/configs/README.md``)."""
    t = torch.clamp(target, 0.0, 1.0)
    return gt_noise * t * (1.0 - t)


def ssim_loss(pred, target, l1_weight: float = 0.0, l2_weight: float = 0.0,
              gt_noise: float = 0.0):
    """1 − SSIM, plus ``l1_weight`` × mean |error| and ``l2_weight`` × mean squared error.

    ``gt_noise`` > 0: the target is a noisy Monte Carlo estimate whose per-pixel variance is
    :func:`gt_noise_variance`; SSIM then discounts it (:func:`ssim_map`'s ``y_noise``), so the
    loss does not reward a prediction for matching the noise's contrast with flatter output.
    The L1 and squared terms need no correction (noise adds a constant to them on average)."""
    noise = gt_noise_variance(target, gt_noise) if gt_noise else None
    loss = 1.0 - ssim(pred, target, noise).mean()
    if l1_weight:
        loss = loss + l1_weight * (pred - target).abs().mean()
    if l2_weight:
        loss = loss + l2_weight * (pred - target).square().mean()
    return loss


def image_metrics(pred: np.ndarray, gt: np.ndarray, depth: np.ndarray | None = None) -> dict:
    """SSIM, RMSE, MAE, PSNR (+ halo and crease RMSE given ``depth``) of one H×W prediction
    (the engine's numpy definition)."""
    from deepao.engine.metrics import image_metrics as numpy_metrics
    return numpy_metrics(pred, gt, depth)
