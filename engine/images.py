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


def label(img: np.ndarray, lines, scale: int = 1) -> np.ndarray:
    """An RGB uint8 copy of ``img`` (H×W or H×W×3, uint8 or float in [0, 1]) with ``lines`` of
    text in a dark box at its top-left corner: tiles people look at say what they show."""
    pil = require("PIL.Image", "labelled images")
    draw_mod = require("PIL.ImageDraw", "labelled images")
    arr = img if img.dtype == np.uint8 else to_uint8(img)
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, -1)
    im = pil.fromarray(np.ascontiguousarray(arr))
    if scale > 1:
        im = im.resize((im.width * scale, im.height * scale), pil.NEAREST)
    draw = draw_mod.Draw(im)
    lines = [lines] if isinstance(lines, str) else list(lines)
    box = draw.multiline_textbbox((3, 2), "\n".join(lines))
    draw.rectangle((0, 0, box[2] + 3, box[3] + 3), fill=(0, 0, 0))
    draw.multiline_text((3, 2), "\n".join(lines), fill=(255, 255, 255))
    return np.asarray(im)
