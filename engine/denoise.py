"""NumPy reference of the depth-aware spatial denoise (``glsl/ao_denoise.glsl``) that follows
GTAO and VBAO: per pixel a Gaussian (σ = 1.5 px) × depth-similarity weighted mean of the AO
over a 5×5 window, or its separable approximation (an x pass, then a y pass over the x pass's
output, 5 taps each; 2r + 1 taps and σ = (r + 1) / 2 px with ``radius`` r,
:data:`~.ao_settings.DENOISE_RADII`), its weight optionally also × max(n·n', 0)^k for the
pixel's and the tap's view-space normals (``normal_power`` k,
:data:`~.ao_settings.DENOISE_NORMAL_POWERS`).
Background pixels (depth not finite and ≥ FLT_MIN, glsl/geometry.glsl's rule) are 1 and give no weight;
windows clamp at the image edge. float64 here, float32 in the shader."""

from __future__ import annotations

import numpy as np

from .ao_settings import DENOISE_FILTERS, check_denoise_normals, check_denoise_radius
from .errors import InputError
from .inference.reference import FLT_MIN    # the one background rule of every reference


def _geometry(d: np.ndarray) -> np.ndarray:
    return np.isfinite(d) & (d >= FLT_MIN)


def _filter(ao: np.ndarray, depth: np.ndarray, sharpness: float, rx: int, ry: int,
            normal: np.ndarray | None, power: int, sigma2: float) -> np.ndarray:
    h, w = depth.shape
    geo = _geometry(depth)
    d = np.where(geo, depth, 1.0).astype(np.float64)
    a = ao.astype(np.float64)
    total, wsum = np.zeros((h, w)), np.zeros((h, w))
    rows, cols = np.arange(h), np.arange(w)
    for y in range(-ry, ry + 1):
        for x in range(-rx, rx + 1):
            r = np.clip(rows + y, 0, h - 1)[:, None]
            c = np.clip(cols + x, 0, w - 1)[None, :]
            ds, ok = d[r, c], geo[r, c]
            rel = np.abs(ds - d) / d / sharpness
            wt = np.where(ok, np.exp(-0.5 * (x * x + y * y) / sigma2) / (1.0 + rel * rel), 0.0)
            if power:
                wt = wt * np.maximum(np.sum(normal[r, c] * normal, axis=-1), 0.0) ** power
            total += wt * a[r, c]
            wsum += wt
    return np.where(geo, total / np.maximum(wsum, 1e-12), 1.0)


def denoise_reference(ao, depth, sharpness: float = 0.05, filter: str = "5x5",
                      normal=None, normal_power: int = 0, radius: int = 2) -> np.ndarray:
    """H×W float32: the denoise of H×W ``ao`` over linear view ``depth`` (0 or non-finite =
    background) with ``filter`` one of :data:`~.ao_settings.DENOISE_FILTERS`; with
    ``normal_power`` k > 0, over H×W×3 unit view-space ``normal`` too (each tap's weight ×
    max(n·n', 0)^k); ``radius`` r ≠ 2 (the separable filter only): 2r + 1 taps an axis."""
    if filter not in DENOISE_FILTERS:
        raise InputError(f"filter={filter!r}: expected one of {', '.join(DENOISE_FILTERS)}")
    check_denoise_normals(normal_power, "normal_power")
    check_denoise_radius(radius, filter, "radius")
    ao, depth = np.asarray(ao, np.float32), np.asarray(depth, np.float32)
    if ao.shape != depth.shape or ao.ndim != 2:
        raise InputError(f"ao {ao.shape} and depth {depth.shape}: expected the same H×W")
    n = None
    if normal_power:
        if normal is None or np.shape(normal) != ao.shape + (3,):
            raise InputError(f"normal: expected an H×W×3 array of {ao.shape + (3,)} for "
                             f"normal_power={normal_power}, got "
                             f"{None if normal is None else np.shape(normal)}")
        n = np.asarray(normal, np.float64)
    s2 = 0.25 * (radius + 1) ** 2          # σ = (r + 1) / 2: 1.5 px at the 5×5's r = 2
    if filter == "5x5":
        out = _filter(ao, depth, sharpness, 2, 2, n, normal_power, s2)
    else:
        out = _filter(_filter(ao, depth, sharpness, radius, 0, n, normal_power, s2), depth,
                      sharpness, 0, radius, n, normal_power, s2)
    return out.astype(np.float32)
