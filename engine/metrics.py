"""Image metrics without torch: SSIM (Gaussian window 11, σ 1.5, data range 1, c1 = 1e-4,
c2 = 9e-4, "valid" filtering, as pytorch_msssim), true RMSE, MAE and PSNR, in float64.

The single definition used by the engine's demos/calibration and by ``deepao eval``;
``deepao.training.metrics`` keeps a torch SSIM for the training loss and is tested against it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import correlate1d

WIN, SIGMA, C1, C2 = 11, 1.5, 1e-4, 9e-4


def _gauss() -> np.ndarray:
    x = np.arange(WIN, dtype=np.float64) - WIN // 2
    g = np.exp(-(x ** 2) / (2 * SIGMA ** 2))
    return g / g.sum()


def _filter(x: np.ndarray) -> np.ndarray:
    g, r = _gauss(), WIN // 2
    y = correlate1d(correlate1d(x, g, axis=0, mode="constant"), g, axis=1, mode="constant")
    return y[r:-r, r:-r]   # the "valid" region


def ssim(x: np.ndarray, y: np.ndarray) -> float:
    """Mean SSIM of two H×W images in [0, 1] (both sides at least 11 pixels)."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    if min(x.shape) < WIN:
        raise ValueError(f"SSIM needs images of at least {WIN}×{WIN}, got {x.shape}")
    mx, my = _filter(x), _filter(y)
    sxx = _filter(x * x) - mx * mx
    syy = _filter(y * y) - my * my
    sxy = _filter(x * y) - mx * my
    s = ((2 * mx * my + C1) / (mx * mx + my * my + C1)) * ((2 * sxy + C2) / (sxx + syy + C2))
    return float(s.mean())


def image_metrics(pred: np.ndarray, gt: np.ndarray) -> dict:
    """SSIM, RMSE, MAE, PSNR of one H×W prediction against its ground truth."""
    err = np.asarray(pred, np.float64) - np.asarray(gt, np.float64)
    mse = float(np.mean(err ** 2))
    return {"ssim": ssim(pred, gt), "rmse": math.sqrt(mse), "mae": float(np.mean(np.abs(err))),
            "psnr": 10 * math.log10(1.0 / mse) if mse > 0 else float("inf")}
