"""EXR I/O for the three buffers the pipeline exchanges.

Conventions (the same for G-buffers, ground truth and predictions):

* ``depth.exr`` — one float32 channel ``Z``: linear view-space depth (positive distance along −Z),
  0 where there is no geometry.
* ``normal.exr`` — float32 channels ``R, G, B``: the view-space unit normal facing the camera,
  (0, 0, 0) where there is no geometry.
* ``ao.exr`` — one float32 channel ``Y``: 1 = open, 0 = fully occluded, 1 where there is no geometry.

Row 0 is the top of the image. Writes go to a temporary name and are renamed into place, so a
killed process never leaves a half-written file under the final name.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from .atomic import atomic_target
from .errors import InputError

CHANNELS = {"depth": ("Z",), "normal": ("R", "G", "B"), "ao": ("Y",)}


def write_exr(path, channels: dict[str, np.ndarray]) -> None:
    """Write float32 channels (each H×W) to ``path`` atomically, ZIP-compressed."""
    path = Path(path)
    shapes = {k: np.shape(v) for k, v in channels.items()}
    if len({s for s in shapes.values()}) != 1 or len(next(iter(shapes.values()))) != 2:
        raise InputError(f"{path}: channels must all be 2-D and of one size, got {shapes}")
    # OpenEXR 3.x writes strided views wrongly: always hand it contiguous copies.
    data = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_target(path) as tmp:
        OpenEXR.File(header, data).write(str(tmp))


def read_exr(path) -> dict[str, np.ndarray]:
    """Read every channel of an EXR as float32 H×W arrays (RGB groups are split)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such EXR file")
    try:
        channels = OpenEXR.File(str(path)).channels()
    except Exception as exc:  # OpenEXR raises bare exceptions for damaged files
        raise InputError(f"{path}: not a readable EXR file ({exc})") from exc
    out = {}
    for name, ch in channels.items():
        px = np.asarray(ch.pixels)
        if px.ndim == 3:  # OpenEXR groups R,G,B(,A) into one "RGB(A)" channel
            for i, c in enumerate(name):
                out[c] = np.ascontiguousarray(px[..., i], dtype=np.float32)
        else:
            out[name] = np.ascontiguousarray(px, dtype=np.float32)
    return out


def _read_kind(path, kind: str, shape=None, allow_nan=False) -> np.ndarray:
    path = Path(path)
    chans = read_exr(path)
    want = CHANNELS[kind]
    missing = [c for c in want if c not in chans]
    if missing:
        raise InputError(f"{path}: {kind} EXR needs channel(s) {', '.join(want)}; "
                         f"missing {', '.join(missing)} (has {', '.join(sorted(chans)) or 'none'})")
    arr = np.stack([chans[c] for c in want], axis=-1) if len(want) > 1 else chans[want[0]]
    if shape is not None and tuple(arr.shape[:2]) != tuple(shape):
        raise InputError(f"{path}: expected {shape[1]}x{shape[0]} (WxH), got "
                         f"{arr.shape[1]}x{arr.shape[0]}")
    if not allow_nan and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{path}: {int((~np.isfinite(arr)).sum())} non-finite value(s) in the "
                         f"{kind} buffer, first at row {bad[0]}, column {bad[1]}")
    return arr


def read_depth(path, shape=None, allow_nan=False) -> np.ndarray:
    """Linear view depth, H×W float32 (0 = background)."""
    return _read_kind(path, "depth", shape, allow_nan)


def read_normal(path, shape=None, allow_nan=False) -> np.ndarray:
    """View-space normals, H×W×3 float32."""
    return _read_kind(path, "normal", shape, allow_nan)


def read_ao(path, shape=None, allow_nan=False) -> np.ndarray:
    """Ambient occlusion, H×W float32 in [0, 1]."""
    return _read_kind(path, "ao", shape, allow_nan)


def write_depth(path, depth: np.ndarray) -> None:
    write_exr(path, {"Z": depth})


def write_normal(path, normal: np.ndarray) -> None:
    normal = np.asarray(normal)
    if normal.ndim != 3 or normal.shape[2] != 3:
        raise InputError(f"{path}: normal buffer must be H×W×3, got {normal.shape}")
    write_exr(path, {"R": normal[..., 0], "G": normal[..., 1], "B": normal[..., 2]})


def write_ao(path, ao: np.ndarray) -> None:
    write_exr(path, {"Y": ao})


def read_gbuffer(folder) -> tuple[np.ndarray, np.ndarray]:
    """``folder/depth.exr`` and ``folder/normal.exr`` of one size, as (depth, normal)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: G-buffer folder does not exist")
    depth = read_depth(folder / "depth.exr")
    normal = read_normal(folder / "normal.exr", shape=depth.shape)
    return depth, normal
