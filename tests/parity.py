"""The one parity helper of the shader tests: an op, or the whole network, through PyTorch, the
numpy reference (:mod:`deepao.engine.inference.reference`) and the generated GLSL, compared at
the tolerances named here. A check passes when the absolute OR the relative error is within
its tolerances, and a failure names the max error, where, and both values.

The chain of trust: each numpy op is checked against its PyTorch op (:func:`check_numpy_ops`),
every GLSL intermediate against the numpy reference of its op (:func:`check_intermediates`),
and the network's AO against PyTorch (:func:`check_network`)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from deepao.engine.inference import reference as ref
from deepao.model_export.freeze import pack_conv
from deepao.training.model import DeepAO, UNetConfig

ATOL_REF = 1e-9                # numpy reference (float64) vs PyTorch (float64) per op
ATOL_OP, RTOL_OP = 1e-5, 1e-4  # one GLSL op (float32) vs its numpy reference on the same input
ATOL_MODEL = 1e-4              # the whole network's AO: GLSL vs PyTorch (float32 chains)


def assert_close(got, want, atol, rtol=0.0, what="value"):
    """Equal shapes, NaN where the other is NaN, and |got − want| ≤ atol or ≤ rtol·|want|."""
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    assert got.shape == want.shape, (what, got.shape, want.shape)
    nan_ok = np.isnan(got) == np.isnan(want)
    assert nan_ok.all(), f"{what}: NaN mismatch at {np.argwhere(~nan_ok)[0]}"
    err = np.abs(np.nan_to_num(got) - np.nan_to_num(want))
    bad = (err > atol) & (err > rtol * np.abs(np.nan_to_num(want)))
    if bad.any():
        i = np.unravel_index(np.argmax(err), err.shape)
        raise AssertionError(f"{what}: max abs error {err.max():.3e} at {i} "
                             f"(got {got[i]}, want {want[i]}); atol {atol}, rtol {rtol}")


def random_model(cfg: UNetConfig | None = None, seed: int = 0) -> DeepAO:
    """A network with seeded weights and non-trivial BatchNorm statistics, in eval mode."""
    torch.manual_seed(seed)
    m = DeepAO(cfg or UNetConfig())
    for bn in m.bn:
        bn.running_mean.uniform_(-0.5, 0.5)
        bn.running_var.uniform_(0.5, 2.0)
        bn.weight.data.uniform_(0.5, 1.5)
        bn.bias.data.uniform_(-0.2, 0.2)
    return m.eval()


def torch_ao(m: DeepAO, depth, normal, radius: float, prior=None, turns: int = 1) -> np.ndarray:
    """The PyTorch network's H×W AO of an H×W depth and H×W×3 normal (and a prior model's
    H×W prior), over ``turns`` (2: the mean with the mirror image's, DeepAO.forward)."""
    args = [torch.from_numpy(np.ascontiguousarray(depth, np.float32))[None, None],
            torch.from_numpy(np.ascontiguousarray(np.asarray(normal, np.float32)
                                                  .transpose(2, 0, 1)))[None],
            torch.tensor([radius], dtype=torch.float32)]
    if prior is not None:
        args.append(torch.from_numpy(np.ascontiguousarray(prior, np.float32))[None, None])
    with torch.no_grad():
        return m(*args, turns=turns)[0, 0].numpy()


def gbuffer_like(rng, h: int, w: int):
    """Random depth in [0.5, 3] with 10 % background, and unnormalised random normals."""
    d = rng.uniform(0.5, 3.0, (h, w)).astype(np.float32)
    d[rng.random((h, w)) < 0.1] = 0
    n = rng.normal(size=(h, w, 3)).astype(np.float32)
    return d, n


def _groups(t: torch.Tensor) -> np.ndarray:
    """(1, C, H, W) torch → (G, H, W, 4) numpy with zero padding lanes (the GPU layout)."""
    c, h, w = t.shape[1:]
    g = (c + 3) // 4
    x = np.zeros((g * 4, h, w))
    x[:c] = t[0].numpy()
    return x.reshape(g, 4, h, w).transpose(0, 2, 3, 1)


def check_numpy_ops(rng, h: int, w: int, groups: int = 2, out_channels: int = 5):
    """Every numpy reference op against its PyTorch op on random (groups·4)-channel input:
    bilinear ×2, 2×2 average pooling (even sizes), 3×3 and 1×1 convs through the packed
    weight layout, leaky ReLU, sigmoid, clamp."""
    x = rng.normal(size=(groups, h, w, 4))
    xt = torch.from_numpy(x.transpose(0, 3, 1, 2).reshape(1, groups * 4, h, w))
    assert_close(ref.upsample2(x), _groups(F.interpolate(xt, scale_factor=2, mode="bilinear",
                                                         align_corners=False)), ATOL_REF,
                 what="upsample2")
    if h % 2 == 0 and w % 2 == 0:
        assert_close(ref.avgpool2(x), _groups(F.avg_pool2d(xt, 2)), ATOL_REF, what="avgpool2")
    for k, taps in ((3, 9), (1, 1)):
        wt = rng.normal(size=(out_channels, groups * 4, k, k))
        bt = rng.normal(size=out_channels)
        block = pack_conv(wt, bt, [groups * 4]).astype(np.float64)
        # the packed weights are float32: compare with torch on the same rounded values
        want = F.conv2d(xt, torch.from_numpy(wt.astype(np.float32).astype(np.float64)),
                        torch.from_numpy(bt.astype(np.float32).astype(np.float64)),
                        padding=k // 2)
        assert_close(ref.conv(x, block, (out_channels + 3) // 4, taps), _groups(want),
                     ATOL_REF, what=f"conv{k}x{k}")
    assert_close(ref.leaky_relu(x, 0.01), _groups(F.leaky_relu(xt, 0.01)), ATOL_REF,
                 what="leaky_relu")
    assert_close(ref.sigmoid(x), _groups(torch.sigmoid(xt)), ATOL_REF, what="sigmoid")
    assert_close(ref.clamp01(x), _groups(xt.clamp(0, 1)), ATOL_REF, what="clamp01")


def check_intermediates(nao, fm, depth, normal, radius: float, prior=None, what: str = ""):
    """Run ``nao`` (a ``NeuralAO`` made with ``keep_intermediates=True``) and compare every
    tensor it materialises, and its AO, with the numpy reference of the same frozen model."""
    want, env = ref.run(fm, depth, normal, radius, keep=True, prior=prior)
    got = nao.run_arrays(depth, normal, radius, prior=prior)
    for key in nao.pack.textures:
        name, grp = key.rsplit(":", 1)
        assert_close(nao.read_tensor(name, int(grp)), env[name][int(grp)], ATOL_OP, RTOL_OP,
                     f"{what} {key}")
    assert_close(got, want, ATOL_OP, RTOL_OP, f"{what} ao")


def check_network(nao, m, depth, normal, radius: float, prior=None, what: str = "ao", **kw):
    """The GLSL network's AO against PyTorch's, within :data:`ATOL_MODEL`; returns the AO."""
    got = nao.run_arrays(depth, normal, radius, prior=prior, **kw)
    assert_close(got, torch_ao(m, depth, normal, radius, prior), ATOL_MODEL, what=what)
    return got
