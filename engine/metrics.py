"""Image metrics without torch: SSIM (Gaussian window 11, σ 1.5, data range 1, c1 = 1e-4,
c2 = 9e-4, "valid" filtering, as pytorch_msssim), true RMSE, MAE and PSNR, in float64; given
the view's depth, also the two errors users complain about:

* **halo RMSE** — within ``HALO_PX`` pixels of a depth discontinuity (a 4-neighbour whose
  depth differs by more than ``EDGE_REL`` of the nearer one, or background next to geometry),
  on geometry pixels: the dark or light rims screen-space AO draws around silhouettes;
* **crease RMSE** — where the ground truth is below ``CREASE_AO`` (creases, contacts, corners),
  on geometry pixels: the occlusion screen-space AO misses or over-darkens.

Either is NaN for a view without such pixels; averages over views skip NaNs
(:func:`mean_metrics`).

The single definition used by the engine's demos/calibration and by ``deepao eval``;
``deepao.training.metrics`` keeps a torch SSIM for the training loss and is tested against it.
"""

from __future__ import annotations

import math

import numpy as np

from .optional import require

WIN, SIGMA, C1, C2 = 11, 1.5, 1e-4, 9e-4
HALO_PX, EDGE_REL, CREASE_AO = 3, 0.05, 0.7
KEYS = ("ssim", "rmse", "mae", "psnr")
REGION_KEYS = ("halo_rmse", "crease_rmse")


def _gauss() -> np.ndarray:
    x = np.arange(WIN, dtype=np.float64) - WIN // 2
    g = np.exp(-(x ** 2) / (2 * SIGMA ** 2))
    return g / g.sum()


def _filter(x: np.ndarray) -> np.ndarray:
    correlate1d = require("scipy.ndimage", "image metrics (SSIM)").correlate1d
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


def edge_band(depth: np.ndarray, px: int = HALO_PX, rel: float = EDGE_REL) -> np.ndarray:
    """H×W bool: geometry pixels within ``px`` pixels (Chebyshev) of a depth discontinuity."""
    maximum_filter = require("scipy.ndimage", "the halo metric").maximum_filter
    z = np.asarray(depth, np.float64)
    fg = np.isfinite(z) & (z > 0)
    zz = np.where(fg, z, 0.0)
    edge = np.zeros(z.shape, bool)
    for a, b, sl_a, sl_b in ((zz[:, 1:], zz[:, :-1], np.s_[:, 1:], np.s_[:, :-1]),
                             (zz[1:, :], zz[:-1, :], np.s_[1:, :], np.s_[:-1, :])):
        fa, fb = a > 0, b > 0
        near = np.minimum(np.where(fa, a, np.inf), np.where(fb, b, np.inf))
        jump = (fa != fb) | (fa & fb & (np.abs(a - b) > rel * near))
        edge[sl_a] |= jump
        edge[sl_b] |= jump
    return maximum_filter(edge, size=2 * px + 1) & fg


def _region_rmse(err: np.ndarray, mask: np.ndarray) -> float:
    return math.sqrt(float(np.mean(err[mask] ** 2))) if mask.any() else float("nan")


def image_metrics(pred: np.ndarray, gt: np.ndarray, depth: np.ndarray | None = None) -> dict:
    """SSIM, RMSE, MAE, PSNR of one H×W prediction against its ground truth; with the view's
    ``depth`` also ``halo_rmse`` and ``crease_rmse`` (module docstring)."""
    err = np.asarray(pred, np.float64) - np.asarray(gt, np.float64)
    mse = float(np.mean(err ** 2))
    out = {"ssim": ssim(pred, gt), "rmse": math.sqrt(mse), "mae": float(np.mean(np.abs(err))),
           "psnr": 10 * math.log10(1.0 / mse) if mse > 0 else float("inf")}
    if depth is not None:
        fg = np.isfinite(depth) & (np.asarray(depth) > 0)
        out["halo_rmse"] = _region_rmse(err, edge_band(depth))
        out["crease_rmse"] = _region_rmse(err, fg & (np.asarray(gt) < CREASE_AO))
    return out


def mean_metrics(rows: list[dict]) -> dict:
    """Per-key means over views; the region errors skip views without such pixels."""
    out = {k: float(np.mean([r[k] for r in rows])) for k in KEYS}
    for k in REGION_KEYS:
        vals = [r[k] for r in rows if k in r and np.isfinite(r[k])]
        if any(k in r for r in rows):
            out[k] = float(np.mean(vals)) if vals else float("nan")
    return out
