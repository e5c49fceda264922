"""PNG output for buffers people look at (atomic writes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_target
from .optional import require


def to_uint8(img: np.ndarray, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    x = (np.nan_to_num(np.asarray(img, np.float64), nan=0.0) - lo) / max(hi - lo, 1e-30)
    return (np.clip(x, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def depth_to_rgb(depth: np.ndarray) -> np.ndarray:
    """Depth as grey (near = bright), background black; scaled per image."""
    valid = depth > 0
    out = np.zeros(depth.shape, np.float64)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [0.5, 99.5])
        out[valid] = 1.0 - 0.85 * np.clip((depth[valid] - lo) / max(hi - lo, 1e-12), 0, 1)
    return to_uint8(out)


def normal_to_rgb(normal: np.ndarray) -> np.ndarray:
    valid = np.any(normal != 0, axis=-1)
    return to_uint8(np.where(valid[..., None], normal * 0.5 + 0.5, 0.0))


def write_png(path, img: np.ndarray) -> None:
    """Write uint8 (H×W or H×W×3) or float in [0,1] image atomically."""
    path = Path(path)
    arr = img if img.dtype == np.uint8 else to_uint8(img)
    image = require("PIL.Image", "writing PNG images")
    with atomic_target(path) as tmp:
        image.fromarray(arr).save(tmp, format="PNG")
