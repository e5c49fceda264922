"""Numpy reference of every graph op, on the GPU layout (tensors as groups of 4 channels).

Tensors are float64 arrays of shape (groups, H, W, 4) with padded lanes zero, so this also
checks the weight packing the shaders use. ``run`` executes a whole :class:`FrozenModel`.
Semantics are PyTorch's (zero-padded convs, avg_pool2d, bilinear upsampling with
align_corners=False and edge clamping).
"""

from __future__ import annotations

import math

import numpy as np

from deepao.engine.prior import check_given
from deepao.engine.format import FrozenModel


FLT_MIN = 1.1754943508222875e-38  # smaller (denormal) depths are background, as on GPUs


def padded_size(h: int, w: int, multiple: int) -> tuple[int, int]:
    """(H, W) rounded up to a multiple of ``multiple`` (2^levels): the size the network runs
    at, the image in its top-left corner."""
    return h + (-h) % multiple, w + (-w) % multiple


def background_depth_feature(clamp: float, scale: float, encoding: str = "linear") -> float:
    """The depth feature of background and padding (see graph.py ``input``): the clamp's
    far end, d/R = clamp (``encoding="log"``: log2 of it), times ``scale``."""
    return (math.log2(clamp) if encoding == "log" else clamp) * scale


def input_features(depth, normal, radius, clamp, scale, multiple, encoding="linear"):
    """(1,Hp,Wp,4) features and the H×W validity mask (see graph.py ``input``)."""
    depth = np.asarray(depth, np.float64)
    normal = np.asarray(normal, np.float64)
    h, w = depth.shape
    hp, wp = padded_size(h, w, multiple)
    with np.errstate(invalid="ignore", over="ignore"):
        valid = np.isfinite(depth) & (depth >= FLT_MIN)
        n = np.where(np.all(np.isfinite(normal), -1, keepdims=True), normal, 0.0)
        ln = np.sqrt(np.sum(n * n, -1, keepdims=True))
        n = np.where(ln > 1e-12, n / np.where(ln > 1e-12, ln, 1.0), 0.0)
        d = np.where(valid, depth / radius, clamp)
    if encoding == "log":
        d = np.log2(np.clip(d, 1.0 / clamp, clamp)) * scale
    else:
        d = np.clip(d, 0.0, clamp) * scale
    x = np.zeros((1, hp, wp, 4))
    x[0, :, :, 0] = background_depth_feature(clamp, scale, encoding)
    x[0, :h, :w, 0] = d
    x[0, :h, :w, 1:] = np.where(valid[..., None], n, 0.0)
    return x, valid


def prior_features(prior, valid, multiple):
    """(1,Hp,Wp,4) prior tensor (see graph.py ``prior``): lane 0 the prior clamped to [0, 1],
    1 on background, where it is not finite and in the padding."""
    prior = np.asarray(prior, np.float64)
    h, w = prior.shape
    hp, wp = padded_size(h, w, multiple)
    ok = valid & np.isfinite(prior)
    x = np.zeros((1, hp, wp, 4))
    x[0, :, :, 0] = 1.0
    x[0, :h, :w, 0] = np.where(ok, np.clip(np.where(ok, prior, 1.0), 0.0, 1.0), 1.0)
    return x


def conv(x: np.ndarray, block: np.ndarray, og: int, taps: int) -> np.ndarray:
    """Zero-padded conv (3×3 if taps == 9, else 1×1) with packed weights + bias."""
    ig, h, w, _ = x.shape
    n_mat = taps * og * ig
    m = block[:n_mat * 4].astype(np.float64).reshape(taps, og, ig, 4, 4)  # [t, o, i, col, row]
    bias = block[n_mat * 4:n_mat * 4 + og].astype(np.float64)
    out = np.zeros((og, h, w, 4))
    if taps == 1:
        out += np.einsum("ihwc,oicr->ohwr", x, m[0])
    else:
        xp = np.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
        for t in range(9):
            ky, kx = divmod(t, 3)
            out += np.einsum("ihwc,oicr->ohwr", xp[:, ky:ky + h, kx:kx + w], m[t])
    return out + bias[:, None, None, :]


def leaky_relu(x, slope):
    return np.where(x >= 0, x, slope * x)


def avgpool2(x):
    g, h, w, c = x.shape
    return x.reshape(g, h // 2, 2, w // 2, 2, c).mean(axis=(2, 4))


def _src_index(n_out):
    src = (np.arange(n_out) + 0.5) / 2.0 - 0.5
    return np.maximum(src, 0.0)


def upsample2(x):
    g, h, w, c = x.shape
    sy, sx = _src_index(2 * h), _src_index(2 * w)
    y0 = np.floor(sy).astype(int)
    x0 = np.floor(sx).astype(int)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    ly, lx = (sy - y0)[None, :, None, None], (sx - x0)[None, None, :, None]
    top = x[:, y0][:, :, x0] * (1 - lx) + x[:, y0][:, :, x1] * lx
    bot = x[:, y1][:, :, x0] * (1 - lx) + x[:, y1][:, :, x1] * lx
    return top * (1 - ly) + bot * ly


FP16_MAX = 65504.0


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def clamp01(x):
    return np.clip(x, 0.0, 1.0)


def run(model: FrozenModel, depth, normal, radius: float, keep: bool = False,
        fp16_tensors=(), prior=None):
    """AO (H×W float64) for one view; with ``keep`` also every intermediate tensor.

    ``prior``: H×W classical AO, required by (and only by) a model with a ``prior`` op.

    ``fp16_tensors``: names of tensors stored as float16 (emulates the fp16-storage runtime:
    values beyond half's range saturate at ±65504, as the shaders' ``fp16_saturate``).
    """
    g = model.graph
    env: dict = {}
    mask = None
    h, w = np.shape(depth)
    check_given(g.prior_spec, prior is not None)
    if prior is not None and np.shape(prior) != (h, w):
        raise ValueError(f"prior is {np.shape(prior)}, depth {(h, w)}: they must match")
    for op in g.ops:
        t = g.tensor(op.output)
        if op.kind == "input":
            env[op.output], mask = input_features(
                depth, normal, radius, op.params["depth_clamp"], op.params["depth_scale"],
                g.multiple, op.params.get("depth_encoding", "linear"))
        elif op.kind == "prior":
            env[op.output] = prior_features(prior, mask, g.multiple)
        elif op.kind in ("conv3x3", "conv1x1"):
            x = np.concatenate([env[p] for i in op.inputs for p in g.parts(i)], axis=0)
            env[op.output] = conv(x, model.conv_block(op), t.groups,
                                  op.taps)
        elif op.kind == "leaky_relu":
            env[op.output] = leaky_relu(env[op.inputs[0]], op.params["slope"])
        elif op.kind == "avgpool2":
            env[op.output] = avgpool2(env[op.inputs[0]])
        elif op.kind == "upsample2":
            env[op.output] = upsample2(env[op.inputs[0]])
        elif op.kind == "concat":
            pass  # consumers read the parts
        elif op.kind == "sigmoid":
            env[op.output] = sigmoid(env[op.inputs[0]])
        elif op.kind == "clamp01":
            env[op.output] = clamp01(env[op.inputs[0]])
        elif op.kind == "output":
            ao = np.where(mask, env[op.inputs[0]][0, :h, :w, 0], 1.0)
            env[op.output] = ao
        else:  # validated at load time; kept for safety
            raise ValueError(f"unknown op {op.kind}")
        if op.output in fp16_tensors and op.output in env:
            env[op.output] = np.clip(env[op.output], -FP16_MAX, FP16_MAX) \
                .astype(np.float16).astype(np.float64)
    out = env[g.ops[-1].output]
    return (out, env) if keep else out
