"""Freeze a trained PyTorch DeepAO into a :class:`FrozenModel` (``deepao export``).

BatchNorm is folded into the preceding conv in float64, then cast to float32:
W' = W·γ/√(σ²+ε), b' = (b − μ)·γ/√(σ²+ε) + β. Needs torch (training extra).
"""

from __future__ import annotations

import numpy as np

from deepao.engine.format import UBO_ALIGN_VEC4, FrozenModel
from deepao.engine.graph import Graph, Op, Tensor


def fold_batchnorm(conv, bn):
    """(W, b) float64 of conv followed by eval-mode BatchNorm (or identity)."""
    w = conv.weight.detach().double().numpy()
    b = conv.bias.detach().double().numpy() if conv.bias is not None else np.zeros(w.shape[0])
    if bn is None or not hasattr(bn, "running_mean"):
        return w, b
    scale = bn.weight.detach().double().numpy() / np.sqrt(
        bn.running_var.detach().double().numpy() + bn.eps)
    w = w * scale[:, None, None, None]
    b = (b - bn.running_mean.detach().double().numpy()) * scale + bn.bias.detach().double().numpy()
    return w, b


def pack_conv(w: np.ndarray, b: np.ndarray, parts: list) -> np.ndarray:
    """Pack (Cout, Cin, k, k) weights and bias into vec4s for an input made of ``parts``
    (channel counts, each padded to whole groups). See graph.py for the layout."""
    cout, cin, kh, kw = w.shape
    if sum(parts) != cin:
        raise ValueError(f"input parts {parts} do not add up to {cin} channels")
    og = (cout + 3) // 4
    lanes = []  # logical input channel -> (group, lane)
    g0 = 0
    for c in parts:
        lanes += [(g0 + k // 4, k % 4) for k in range(c)]
        g0 += (c + 3) // 4
    ig = g0
    taps = kh * kw
    blocks = np.zeros((taps, og, ig, 4, 4), np.float64)  # [..., column, row]
    for ci, (g, lane) in enumerate(lanes):
        for co in range(cout):
            blocks[:, co // 4, g, lane, co % 4] = w[co, ci].reshape(-1)
    bias = np.zeros((og, 4))
    bias.reshape(-1)[:cout] = b
    return np.concatenate([blocks.reshape(-1, 4), bias]).astype(np.float32)


def freeze(model, meta: dict | None = None) -> FrozenModel:
    """Graph + packed weights of a :class:`deepao.training.model.DeepAO`."""
    model = model.eval()
    cfg = model.cfg
    tensors: dict = {}
    ops: list = []
    blocks: list = []
    offset = [0]

    def tensor(name, ch, level):
        tensors[name] = Tensor(name, int(ch), int(level))
        return name

    def parts(name):
        """Channel counts of the tensors that make up ``name`` (a concat is its parts)."""
        op = next((o for o in ops if o.output == name), None)
        if op is not None and op.kind == "concat":
            return [c for i in op.inputs for c in parts(i)]
        return [tensors[name].channels]

    def add_conv(kind, inp, out, w, b):
        packed = pack_conv(w, b, [c for i in inp for c in parts(i)])
        pad = (-offset[0]) % UBO_ALIGN_VEC4
        if pad:
            blocks.append(np.zeros((pad, 4), np.float32))
            offset[0] += pad
        ops.append(Op(kind, inp, out, {"cin": int(w.shape[1]), "cout": int(w.shape[0])},
                      offset[0], len(packed)))
        blocks.append(packed)
        offset[0] += len(packed)

    norm = {"depth_clamp": cfg.depth_clamp, "depth_scale": cfg.depth_scale}
    if cfg.depth_encoding != "linear":      # linear models' files stay as they were
        norm["depth_encoding"] = cfg.depth_encoding
    x = tensor("x", 4, 0)
    ops.append(Op("input", [], x, dict(norm)))
    prior = None
    cur, level = x, 0
    if getattr(cfg, "prior", None) is not None:
        # the classical AO the host renders, as a fifth input and a head input
        prior = tensor("prior", 1, 0)
        ops.append(Op("prior", [], prior, {"spec": dict(cfg.prior)}))
        cur = tensor("x_prior", 5, 0)
        ops.append(Op("concat", [x, prior], cur))
    skips = []
    for i, conv in enumerate(model.down):
        w, b = fold_batchnorm(conv, None)
        c = tensor(f"down{i}_conv", conv.out_channels, level)
        add_conv("conv3x3", [cur], c, w, b)
        a = tensor(f"down{i}", conv.out_channels, level)
        ops.append(Op("leaky_relu", [c], a, {"slope": cfg.slope}))
        skips.append(a)
        level += 1
        cur = tensor(f"pool{i}", conv.out_channels, level)
        ops.append(Op("avgpool2", [a], cur))
    for j, (conv, bn) in enumerate(zip(model.up, model.bn)):
        skip = skips[-1 - j]
        level -= 1
        u = tensor(f"up{j}_upsampled", tensors[cur].channels, level)
        ops.append(Op("upsample2", [cur], u))
        cat = tensor(f"up{j}_concat", tensors[u].channels + tensors[skip].channels, level)
        ops.append(Op("concat", [u, skip], cat))
        w, b = fold_batchnorm(conv, bn)
        c = tensor(f"up{j}_conv", conv.out_channels, level)
        add_conv("conv3x3", [cat], c, w, b)
        cur = tensor(f"up{j}", conv.out_channels, level)
        ops.append(Op("leaky_relu", [c], cur, {"slope": cfg.slope}))
    w, b = fold_batchnorm(model.head, None)
    h = tensor("head", 1, 0)
    if prior is not None:
        head_in = tensor("head_in", tensors[cur].channels + 1, 0)
        ops.append(Op("concat", [cur, prior], head_in))
        cur = head_in
    add_conv("conv1x1", [cur], h, w, b)
    squash = "sigmoid" if getattr(cfg, "output", "sigmoid") == "sigmoid" else "clamp01"
    s = tensor(squash, 1, 0)
    ops.append(Op(squash, [h], s))
    ao = tensor("ao", 1, 0)
    ops.append(Op("output", [s, x], ao))
    graph = Graph(tensors, ops, cfg.levels, norm)
    graph.validate()
    weights = np.concatenate(blocks) if blocks else np.zeros((0, 4), np.float32)
    return FrozenModel(graph, weights, dict(meta or {}, config=cfg.to_dict()))
