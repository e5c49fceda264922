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
from .atomic import atomic_target
from .errors import InputError
from .optional import require

CHANNELS = {"depth": ("Z",), "normal": ("R", "G", "B"), "ao": ("Y",)}


def write_exr(path, channels: dict[str, np.ndarray]) -> None:
    """Write float32 channels (each H×W) to ``path`` atomically, ZIP-compressed."""
    path = Path(path)
    shapes = {k: np.shape(v) for k, v in channels.items()}
    if len({s for s in shapes.values()}) != 1 or len(next(iter(shapes.values()))) != 2:
        raise InputError(f"{path}: channels must all be 2-D and of one size, got {shapes}")
    # OpenEXR 3.x writes strided views wrongly: always hand it contiguous copies.
    data = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    OpenEXR = require("OpenEXR", "writing EXR files")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_target(path) as tmp:
        OpenEXR.File(header, data).write(str(tmp))


def read_exr(path) -> dict[str, np.ndarray]:
    """Read every channel of an EXR as float32 H×W arrays (RGB groups are split)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such EXR file")
    OpenEXR = require("OpenEXR", "reading EXR files")
    try:
        channels = OpenEXR.File(str(path)).channels()
    except Exception as exc:  # OpenEXR raises bare exceptions for damaged files
        raise InputError(f"{path}: not a readable EXR file ({exc})") from exc
    out = {}
    for name, ch in channels.items():
        px = np.asarray(ch.pixels)
        if px.ndim == 3:  # OpenEXR groups R,G,B(,A) into "RGB(A)", layer.R,G,B into "layer"
            parts = list(name) if name in ("RGB", "RGBA") else \
                [f"{name}.{c}" for c in "RGBA"[:px.shape[-1]]]
            for i, c in enumerate(parts):
                out[c] = np.ascontiguousarray(px[..., i], dtype=np.float32)
        else:
            out[name] = np.ascontiguousarray(px, dtype=np.float32)
    return out


# Which channels hold what. A scalar buffer (depth, AO): the writer's own name first, then the
# only channel of a single-channel file whatever its name (``Y`` is what most tools write),
# then names that say what they hold. Normals: the first of these triples that is present.
SCALAR_NAMES = {"depth": ("Z", "depth", "Depth", "depth.Z", "depth.V", "D"),
                "ao": ("Y", "AO", "ao", "occlusion", "ao.Y", "ao.V")}
NORMAL_GROUPS = [tuple(f"{pre}{c}" for c in cs)
                 for pre in ("", "N.", "normal.", "Normal.", "normals.")
                 for cs in (("R", "G", "B"), ("X", "Y", "Z"), ("x", "y", "z"))]
OPTION = {"depth": "--depth-channel", "ao": "--ao-channel", "normal": "--normal-channels"}


def _pick_scalar(path: Path, kind: str, chans: dict, channel: str | None) -> str:
    names = sorted(chans)
    if channel is not None:
        if channel not in chans:
            raise InputError(f"{path}: no channel {channel!r} ({OPTION[kind]}); it has "
                             f"{', '.join(names) or 'none'}")
        return channel
    if CHANNELS[kind][0] in chans:
        return CHANNELS[kind][0]
    if len(chans) == 1:
        return names[0]
    named = [c for c in SCALAR_NAMES[kind] if c in chans]
    if len(named) == 1:
        return named[0]
    raise InputError(f"{path}: which channel is the {kind}? It has {', '.join(names) or 'none'}"
                     f"; pick one with {OPTION[kind]} NAME")


def _pick_normal(path: Path, chans: dict, channels) -> tuple:
    names = sorted(chans)
    if channels is not None:
        group = tuple(channels.split(",")) if isinstance(channels, str) else tuple(channels)
        missing = [c for c in group if c not in chans]
        if len(group) != 3 or missing:
            raise InputError(f"{path}: {OPTION['normal']} needs 3 channels present in the file, "
                             f"got {','.join(group)} (it has {', '.join(names) or 'none'})")
        return group
    found = [g for g in NORMAL_GROUPS if all(c in chans for c in g)]
    if len(found) == 1:
        return found[0]
    if not found:
        raise InputError(f"{path}: normal EXR needs channels R,G,B, X,Y,Z or N.x,N.y,N.z; it has "
                         f"{', '.join(names) or 'none'} (pick three with {OPTION['normal']} "
                         "A,B,C)")
    raise InputError(f"{path}: several channel triples could be the normals "
                     f"({'; '.join(','.join(g) for g in found)}); pick one with "
                     f"{OPTION['normal']} A,B,C")


def _read_kind(path, kind: str, shape=None, allow_nan=False, channel=None) -> np.ndarray:
    path = Path(path)
    chans = read_exr(path)
    if kind == "normal":
        arr = np.stack([chans[c] for c in _pick_normal(path, chans, channel)], axis=-1)
    else:
        arr = chans[_pick_scalar(path, kind, chans, channel)]
    if shape is not None and tuple(arr.shape[:2]) != tuple(shape):
        raise InputError(f"{path}: expected {shape[1]}x{shape[0]} (WxH), got "
                         f"{arr.shape[1]}x{arr.shape[0]}")
    if not allow_nan and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{path}: {int((~np.isfinite(arr)).sum())} non-finite value(s) in the "
                         f"{kind} buffer, first at row {bad[0]}, column {bad[1]}")
    return arr


def read_depth(path, shape=None, allow_nan=False, channel=None) -> np.ndarray:
    """Linear view depth, H×W float32 (0 = background). ``channel``: which channel (default:
    ``Z``, else the only one of a single-channel file, else one named like depth)."""
    return _read_kind(path, "depth", shape, allow_nan, channel)


def read_normal(path, shape=None, allow_nan=False, channels=None) -> np.ndarray:
    """View-space normals, H×W×3 float32, from ``R,G,B``, ``X,Y,Z`` or ``N.x,N.y,N.z`` (or the
    three ``channels`` given, e.g. ``"N.X,N.Y,N.Z"``)."""
    return _read_kind(path, "normal", shape, allow_nan, channels)


def read_ao(path, shape=None, allow_nan=False, channel=None) -> np.ndarray:
    """Ambient occlusion, H×W float32 in [0, 1]. ``channel`` as for :func:`read_depth`
    (default ``Y``)."""
    return _read_kind(path, "ao", shape, allow_nan, channel)


def write_depth(path, depth: np.ndarray) -> None:
    write_exr(path, {"Z": depth})


def write_normal(path, normal: np.ndarray) -> None:
    normal = np.asarray(normal)
    if normal.ndim != 3 or normal.shape[2] != 3:
        raise InputError(f"{path}: normal buffer must be H×W×3, got {normal.shape}")
    write_exr(path, {"R": normal[..., 0], "G": normal[..., 1], "B": normal[..., 2]})


def write_ao(path, ao: np.ndarray) -> None:
    write_exr(path, {"Y": ao})


def read_gbuffer(folder, depth_channel=None, normal_channels=None) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """``folder/depth.exr`` and ``folder/normal.exr`` of one size, as (depth, normal)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: G-buffer folder does not exist")
    depth = read_depth(folder / "depth.exr", channel=depth_channel)
    normal = read_normal(folder / "normal.exr", shape=depth.shape, channels=normal_channels)
    return depth, normal
