"""The ``.deepao`` frozen-model file, read and written with numpy only.

Layout (little-endian)::

    8 bytes   magic  b"DEEPAOGL"
    u32       format version (FORMAT_VERSION)
    u32       header length H (≤ 1 MiB)
    H bytes   UTF-8 JSON header: graph, model/training config, blob length, dataset recipe
    B bytes   weight blob: float32 vec4s (16-byte aligned blocks; see graph.py for packing)
    32 bytes  SHA-256 of everything above

The same blob bytes serve as a std140 UBO range (``mat4``/``vec4`` arrays) and as an RGBA32F
texture (one texel per vec4). The loader rejects a wrong magic or version, a bad checksum,
truncated data, sizes that do not add up and ops it does not know, each with a clear message
naming the file; it never allocates more than the file's size.
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepao.engine.atomic import atomic_write_bytes
from deepao.engine.errors import InputError
from deepao.engine.footprint import recorded_focal_px

from .graph import Graph

MAGIC = b"DEEPAOGL"
FORMAT_VERSION = 1
MAX_HEADER = 1 << 20
MAX_BLOB = 256 << 20
UBO_ALIGN_VEC4 = 16   # conv blocks start on 256-byte boundaries (GL_UNIFORM_BUFFER_OFFSET_ALIGNMENT)


@dataclass
class FrozenModel:
    graph: Graph
    weights: np.ndarray     # (N, 4) float32
    meta: dict              # config, training config, recipe, metrics...

    @property
    def train_focal_px(self) -> float | None:
        """Focal length in pixels of the training images (None: not recorded); see
        :mod:`deepao.engine.footprint`."""
        return recorded_focal_px(self.meta.get("train_focal_px"))

    def conv_block(self, op) -> np.ndarray:
        return self.weights[op.weight_offset:op.weight_offset + op.weight_vec4s]


def save(path, model: FrozenModel) -> None:
    path = Path(path)
    blob = np.ascontiguousarray(model.weights, dtype="<f4").tobytes()
    header = json.dumps({"graph": model.graph.to_dict(), "blob_bytes": len(blob),
                         "meta": model.meta}, sort_keys=True).encode()
    body = MAGIC + struct.pack("<II", FORMAT_VERSION, len(header)) + header + blob
    data = body + hashlib.sha256(body).digest()
    atomic_write_bytes(path, data)


def loads(data: bytes, where: str = "model") -> FrozenModel:
    if len(data) < 16 + 32:
        raise InputError(f"{where}: truncated ({len(data)} bytes): not a .deepao model file")
    if data[:8] != MAGIC:
        raise InputError(f"{where}: not a .deepao model file (bad magic {data[:8]!r})")
    version, hlen = struct.unpack("<II", data[8:16])
    if version != FORMAT_VERSION:
        raise InputError(f"{where}: model format version {version}, this runtime reads "
                         f"version {FORMAT_VERSION}; re-export the model")
    if hlen > MAX_HEADER or 16 + hlen + 32 > len(data):
        raise InputError(f"{where}: truncated or corrupt header (length {hlen}, file "
                         f"{len(data)} bytes)")
    body, digest = data[:-32], data[-32:]
    if hashlib.sha256(body).digest() != digest:
        raise InputError(f"{where}: checksum mismatch: the file is corrupt or truncated")
    try:
        header = json.loads(body[16:16 + hlen].decode())
        graph = Graph.from_dict(header["graph"])
        blob_bytes = int(header["blob_bytes"])
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise InputError(f"{where}: malformed header ({type(exc).__name__}: {exc})") from None
    if blob_bytes != len(body) - 16 - hlen or blob_bytes % 16 or blob_bytes > MAX_BLOB:
        raise InputError(f"{where}: weight blob of {len(body) - 16 - hlen} bytes, header says "
                         f"{blob_bytes}")
    try:
        graph.validate(where)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    n_vec4 = blob_bytes // 16
    for op in graph.ops:
        if op.kind in ("conv3x3", "conv1x1"):
            if op.weight_offset < 0 or op.weight_vec4s < 0 or \
                    op.weight_offset + op.weight_vec4s > n_vec4:
                raise InputError(f"{where}: op {op.output!r} weights out of the blob's range")
            taps = op.taps
            og = graph.tensor(op.output).groups
            need = taps * og * graph.input_groups(op) * 4 + og
            if op.weight_vec4s != need:
                raise InputError(f"{where}: op {op.output!r} has {op.weight_vec4s} weight "
                                 f"vec4s, its shape needs {need}")
    w = np.frombuffer(body, dtype="<f4", count=n_vec4 * 4, offset=16 + hlen).reshape(-1, 4)
    return FrozenModel(graph, w.astype(np.float32), header.get("meta", {}))


def load(path) -> FrozenModel:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: model file does not exist")
    size = path.stat().st_size
    if size > MAX_BLOB + MAX_HEADER + 64:
        raise InputError(f"{path}: {size} bytes is too large for a DeepAO model")
    return loads(path.read_bytes(), str(path))
