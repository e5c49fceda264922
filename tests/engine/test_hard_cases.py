"""Hard cases: the pass never emits NaN, sanitises bad inputs, stays deterministic, and does
not leak GL objects."""

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings, strategies as st

from parity import ATOL_MODEL, torch_ao

from deepao.engine.ao_pass import METHODS, AmbientOcclusion
from deepao.engine.camera import Camera
from deepao.engine.inference.runtime import NeuralAO
from deepao.model_export.freeze import freeze
from deepao.training.model import DeepAO, UNetConfig

SPECIAL = [0.0, -0.0, np.nan, np.inf, -np.inf, 1e-42, 1e-30, 1e20, -1.0]


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    m = DeepAO(UNetConfig(output="sigmoid")).eval()
    return m, freeze(m)


def nasty(rng, h, w, scale=1.0):
    d = (rng.uniform(0.5, 3.0, (h, w)) * scale).astype(np.float32)
    n = rng.normal(size=(h, w, 3)).astype(np.float32)
    k = max(1, h * w // 5)
    for arr, shape in ((d, (h, w)), (n, (h, w, 3))):
        idx = tuple(rng.integers(0, s, k) for s in shape)
        arr[idx] = rng.choice(np.array(SPECIAL, np.float32), k)
    d[:, : max(1, w // 4)] *= 1e4             # a 10^4 depth discontinuity
    return d, n


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(h=st.sampled_from([1, 2, 3, 7, 13, 31]), w=st.sampled_from([1, 2, 5, 17, 29]),
       scale=st.sampled_from([1e-3, 1.0, 1e3]), seed=st.integers(0, 1000))
def test_deepao_sanitises_and_matches_torch(ctx, model, h, w, scale, seed):
    m, fm = model
    rng = np.random.default_rng(seed)
    d, n = nasty(rng, h, w, scale)
    want = torch_ao(m, d, n, 0.5 * scale)
    for backend in ("compute", "fragment"):
        nao = NeuralAO(ctx, fm, backend)
        got = nao.run_arrays(d, n, 0.5 * scale)
        nao.release()
        assert np.all(np.isfinite(got)) and got.min() >= 0 and got.max() <= 1
        bad = ~(np.isfinite(d) & (d > 0))
        assert np.all(got[bad] == 1)
        np.testing.assert_allclose(got, want, atol=ATOL_MODEL, rtol=0)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_survives_nasty_input(ctx, model, method, rng):
    d, n = nasty(rng, 23, 37)
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=37, height=23, near=1e-3, far=1e5)
    kw = {"model": model[1]} if method == "deepao" else {}
    ao = AmbientOcclusion(ctx, method, radius=0.5, **kw)
    a = ao.render_arrays(d, n, cam)
    b = ao.render_arrays(d, n, cam)
    ao.release()
    assert np.all(np.isfinite(a)) and a.min() >= 0 and a.max() <= 1, method
    assert np.array_equal(a, b)                # deterministic run to run


def test_grazing_normals_and_wide_image(ctx, model):
    m, fm = model
    d = np.full((2, 4096), 2.0, np.float32)
    n = np.zeros((2, 4096, 3), np.float32)
    n[..., 0] = 1.0                            # normal ⟂ view direction
    nao = NeuralAO(ctx, fm, "compute")
    got = nao.run_arrays(d, n, 1.0)
    nao.release()
    np.testing.assert_allclose(got, torch_ao(m, d, n, 1.0), atol=ATOL_MODEL)


def test_fused_unfused_bit_identical_runs(ctx, model, rng):
    """Same driver: bit-identical run to run (fused and unfused each); fused and unfused agree
    to 1e-6 — the fused bottleneck interpolates four filtered pooling samples in the shader,
    the unfused chain filters the stored pooled tensor: the same maths, rounded differently."""
    _, fm = model
    d, n = nasty(rng, 20, 24)
    for backend in ("compute", "fragment"):
        outs = []
        for fused in (True, True, False, False):
            nao = NeuralAO(ctx, fm, backend, fused=fused)
            outs.append(nao.run_arrays(d, n, 0.5))
            nao.release()
        for a, b in ((0, 1), (2, 3)):
            assert np.array_equal(outs[a], outs[b]), \
                (backend, a, b, float(np.abs(outs[a] - outs[b]).max()))
        np.testing.assert_allclose(outs[2], outs[0], rtol=0, atol=1e-6, err_msg=backend)


class GLObjectCounter:
    """Counts live moderngl objects created through a context (released ones have an
    InvalidObject mglo). GL names can't be used for this: Mesa does not recycle them."""

    KINDS = ("texture", "framebuffer", "buffer", "renderbuffer", "depth_renderbuffer",
             "vertex_array", "program", "compute_shader")

    def __init__(self, ctx, monkeypatch):
        self.objects = []
        for kind in self.KINDS:
            orig = getattr(ctx, kind)

            def make(*a, _orig=orig, **k):
                o = _orig(*a, **k)
                self.objects.append(o)
                return o
            monkeypatch.setattr(ctx, kind, make)

    @property
    def live(self) -> int:
        import moderngl
        return sum(1 for o in self.objects if not isinstance(o.mglo, moderngl.InvalidObject))


def rss_mib() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1]) / 1024
    return 0.0


def test_no_gl_object_leak_over_many_frames(ctx, model, rng, monkeypatch):
    counter = GLObjectCounter(ctx, monkeypatch)
    ao = AmbientOcclusion(ctx, "deepao", radius=0.5, model=model[1])
    g = AmbientOcclusion(ctx, "gtao", radius=0.5)
    # no normals + half resolution: the reconstruction pre-pass and the 2×2 downsample
    # render into multi-target framebuffers, which a resize must replace, not add to
    r = AmbientOcclusion(ctx, "hbao", radius=0.5, resolution=0.5)
    sizes = [(16, 12), (9, 7), (20, 20)]
    data = {s: nasty(rng, s[1], s[0]) for s in sizes}
    cam = {s: Camera(eye=(0, 0, 0), target=(0, 0, -1), width=s[0], height=s[1]) for s in sizes}
    for p in ("low", "medium", "high"):  # warm-up: every program compiled once
        g.configure(preset=p)
        for s in sizes:
            ao.render_arrays(*data[s], cam[s])
            g.render_arrays(*data[s], cam[s])
            r.render_arrays(data[s][0], None, cam[s])
    live0, rss0 = counter.live, rss_mib()
    for i in range(1000):
        s = sizes[(i // 50) % len(sizes)]
        if i % 100 == 0:
            g.configure(preset=("low", "medium", "high")[(i // 100) % 3])
        ao.render_arrays(*data[s], cam[s])
        g.render_arrays(*data[s], cam[s])
        r.render_arrays(data[s][0], None, cam[s])
    assert counter.live <= live0 + 4, (live0, counter.live)   # + this frame's resize targets
    assert rss_mib() - rss0 < 64
    ao.release()
    g.release()
    r.release()
    # what stays: the per-context program cache and the 1×1 "parking" framebuffer (+ its
    # renderbuffer) that release_framebuffers keeps per context
    from deepao.engine import shader_source
    cached = sum(1 for o in counter.objects if any(o is p for p in shader_source._PROGRAMS.values()))
    assert cached <= counter.live <= cached + 2, (counter.live, cached)


def _resign(body: bytes) -> bytes:
    import hashlib
    return body + hashlib.sha256(body).digest()


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_loader_fuzz_never_crashes(data):
    """Truncations, bit flips and re-signed mutated headers: InputError, nothing else."""
    import json
    import struct
    from deepao.engine.errors import InputError
    from deepao.engine import format as fmt
    torch.manual_seed(0)
    fm = freeze(DeepAO(UNetConfig(widths=(4, 8))).eval())
    import tempfile, os
    with tempfile.TemporaryDirectory() as tmp:
        p = os.path.join(tmp, "m.deepao")
        fmt.save(p, fm)
        raw = open(p, "rb").read()
    kind = data.draw(st.sampled_from(["truncate", "flip", "header"]))
    if kind == "truncate":
        blob = raw[:data.draw(st.integers(0, len(raw) - 1))]
    elif kind == "flip":
        i = data.draw(st.integers(0, len(raw) - 1))
        blob = raw[:i] + bytes([raw[i] ^ (1 << data.draw(st.integers(0, 7)))]) + raw[i + 1:]
    else:
        hlen = struct.unpack("<I", raw[12:16])[0]
        header = json.loads(raw[16:16 + hlen])
        body_blob = raw[16 + hlen:-32]
        what = data.draw(st.sampled_from(["channels", "level", "offset", "count", "op", "blob",
                                          "levels"]))
        g = header["graph"]
        if what == "channels":
            g["tensors"][1]["channels"] = data.draw(st.sampled_from([0, -1, 10 ** 9]))
        elif what == "level":
            g["tensors"][1]["level"] = 10 ** 6
        elif what == "offset":
            g["ops"][1]["weight_offset"] = data.draw(st.sampled_from([-5, 10 ** 12]))
        elif what == "count":
            g["ops"][1]["weight_vec4s"] += 1
        elif what == "op":
            del g["ops"][data.draw(st.integers(0, len(g["ops"]) - 1))]
        elif what == "blob":
            header["blob_bytes"] = 10 ** 12
        else:
            g["levels"] = "many"
        h = json.dumps(header).encode()
        blob = _resign(raw[:8] + struct.pack("<II", 1, len(h)) + h + body_blob)
    with pytest.raises(InputError):
        fmt.loads(blob, "fuzz")


def test_batchnorm_near_zero_variance_exports_exactly(ctx, rng):
    torch.manual_seed(2)
    m = DeepAO(UNetConfig(output="sigmoid")).eval()
    for bn in m.bn:
        bn.running_var.fill_(1e-12)          # folded scale ≈ γ/√eps: large weights
        bn.running_mean.uniform_(-0.1, 0.1)
    fm = freeze(m)
    assert np.all(np.isfinite(fm.weights))
    d, n = nasty(rng, 19, 21)
    want = torch_ao(m, d, n, 0.5)
    nao = NeuralAO(ctx, fm, "compute")
    got = nao.run_arrays(d, n, 0.5)
    nao.release()
    np.testing.assert_allclose(got, want, atol=1e-4, rtol=1e-4)


def test_two_passes_in_one_context_do_not_interfere(ctx, model, rng):
    d1, n1 = nasty(rng, 20, 30)
    d2, n2 = nasty(rng, 11, 13)
    c1 = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=30, height=20)
    c2 = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=13, height=11)
    a = AmbientOcclusion(ctx, "deepao", radius=0.5, model=model[1])
    b = AmbientOcclusion(ctx, "gtao", radius=0.7)
    alone_a = a.render_arrays(d1, n1, c1)
    alone_b = b.render_arrays(d2, n2, c2)
    for _ in range(3):
        got_b = b.render_arrays(d2, n2, c2)
        got_a = a.render_arrays(d1, n1, c1)
        assert np.array_equal(got_a, alone_a) and np.array_equal(got_b, alone_b)
    a.release()
    b.release()


@pytest.mark.parametrize("reversed_z", [False, True])
def test_extreme_near_far_hardware_depth(ctx, reversed_z, rng):
    n_, f_ = 1e-3, 1e5
    d = rng.uniform(0.01, 5e4, (17, 23)).astype(np.float32)
    d[:3] = 0
    z = np.where(d > 0, (f_ + n_) / (f_ - n_) - 2 * f_ * n_ / ((f_ - n_) * np.maximum(d, 1e-9)),
                 1.0)
    win = np.where(d > 0, (z + 1) / 2, 1.0).astype(np.float32)
    if reversed_z:
        win = 1 - win
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=23, height=17, near=n_, far=f_)
    for method in METHODS[1:]:
        ao = AmbientOcclusion(ctx, method, radius=10.0, depth_mode="hardware",
                              reversed_z=reversed_z)
        a = ao.render_arrays(win, None, cam)
        ao.release()
        assert np.all(np.isfinite(a)) and a.min() >= 0 and a.max() <= 1, method
        assert np.all(a[:3] == 1), method


@pytest.mark.parametrize("peak", [1e-4, 6e4, 1e6])   # half's subnormals, its limit, beyond
def test_fp16_storage_near_its_range_limits(ctx, rng, peak):
    """The first level's tensor is scaled to ``peak`` (its consumers' weights scaled back, so the
    fp32 network is unchanged): fp16 storage stays finite, in [0, 1], and matches the
    fp16-emulating reference (saturating at ±65504); within half's range it also matches fp32."""
    import torch.nn.functional as F
    from deepao.engine.inference import reference as ref
    from deepao.training.model import normalise_inputs
    torch.manual_seed(3)
    m = DeepAO(UNetConfig(output="sigmoid")).eval()
    d, n = nasty(rng, 19, 21)
    want32 = torch_ao(m, d, n, 0.5)
    with torch.no_grad():
        x, _ = normalise_inputs(torch.from_numpy(np.nan_to_num(d))[None, None],
                                torch.from_numpy(n.transpose(2, 0, 1).copy())[None],
                                torch.tensor([0.5]), m.cfg)
        k = peak / float(F.leaky_relu(m.down[0](x), m.cfg.slope).abs().max())
        w0 = m.cfg.widths[0]
        m.down[0].weight *= k
        m.down[0].bias *= k
        m.down[1].weight /= k
        m.up[-1].weight[:, -w0:] /= k          # the skip channels come last in the concat
    fm = freeze(m)
    for backend in ("compute", "fragment"):
        nao = NeuralAO(ctx, fm, backend, fp16=True)
        try:
            stored = {p.output for p in nao.passes if p.output != "ao"}
            got = nao.run_arrays(d, n, 0.5)
        finally:
            nao.release()
        assert np.all(np.isfinite(got)) and got.min() >= 0 and got.max() <= 1, backend
        want16 = ref.run(fm, d, n, 0.5, fp16_tensors=stored)
        err = float(np.abs(got - want16).max())
        assert err <= 5e-3, (backend, peak, err)
        if peak <= 65504:
            err32 = float(np.abs(got - want32).max())
            assert err32 <= 5e-3, (backend, peak, err32)


def sanitised(d, n):
    """What the passes make of bad input: depth that is not finite ≥ FLT_MIN → background (0);
    normals whose squared length is not a finite float32 above 1e-24 → none (0, reconstructed),
    others unit length."""
    good_d = np.isfinite(d) & (d >= np.finfo(np.float32).tiny)
    with np.errstate(over="ignore", invalid="ignore"):
        l2 = (n.astype(np.float32) ** 2).sum(-1, keepdims=True)
    good_n = np.isfinite(n).all(-1, keepdims=True) & np.isfinite(l2) & (l2 > 1e-24)
    nn = np.where(good_n, n / np.sqrt(np.where(good_n, l2, 1.0)), 0.0).astype(np.float32)
    return np.where(good_d, d, 0.0).astype(np.float32), nn


# ~1 mm and ~1 km for a 1 m scene; powers of two scale float rounding exactly, so any
# absolute (world-unit) constant in a shader shows up as a difference, not as rounding noise
SCALES = (2.0 ** -10, 1.0, 2.0 ** 10)


@pytest.mark.parametrize("method", METHODS[1:])
def test_classical_methods_match_their_sanitised_and_rescaled_reference(ctx, method, rng):
    """The classical passes have no numpy port; their reference is the same pass on clean
    input: nasty input gives what its sanitised version gives (bad values never propagate),
    and scaling a well-formed view's depth, radius and near/far together (mm … km) leaves
    the AO unchanged."""
    d, n = nasty(rng, 23, 37)
    # a well-formed view for the scale check: depths 0.5…3 and ×10^4 behind, some sky
    clean_d = np.where(np.isfinite(d) & (np.abs(d) > 1e-3), np.abs(d), 0.0)
    clean_d = np.where(clean_d < 1e6, clean_d, 0.0).astype(np.float32)
    clean_n = sanitised(clean_d, n)[1]
    ao = AmbientOcclusion(ctx, method, radius=0.5)
    out = {}
    try:
        for scale in SCALES:
            cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=37, height=23,
                         near=1e-3 * scale, far=1e5 * scale)
            ao.configure(radius=0.5 * scale)
            ds, ns = sanitised(d * np.float32(scale), n)
            got = ao.render_arrays(d * np.float32(scale), n, cam)
            assert np.all(np.isfinite(got)) and got.min() >= 0 and got.max() <= 1
            np.testing.assert_allclose(got, ao.render_arrays(ds, ns, cam), atol=1e-5, rtol=0,
                                       err_msg=f"{method}: nasty vs sanitised input, ×{scale}")
            out[scale] = ao.render_arrays(clean_d * np.float32(scale), clean_n, cam)
    finally:
        ao.release()
    for scale in (SCALES[0], SCALES[2]):
        np.testing.assert_allclose(out[scale], out[1.0], atol=1e-5, rtol=0,
                                   err_msg=f"{method}: scene and radius ×{scale}")


@pytest.mark.parametrize("method", METHODS)
def test_every_method_on_tiny_prime_wide_grazing_and_sky_views(ctx, model, method, rng):
    """1×1, 2×2, prime and 4096-wide views; normals ⟂ view; sky everywhere and at the borders:
    finite, in [0, 1], sky exactly 1 (deepao: also equal to PyTorch)."""
    backends = ("compute", "fragment") if method == "deepao" else (None,)
    for backend in backends:
        kw = {"model": model[1], "backend": backend} if method == "deepao" else {}
        ao = AmbientOcclusion(ctx, method, radius=0.5, **kw)
        try:
            for h, w in ((1, 1), (2, 2), (13, 7), (2, 4096)):
                d = rng.uniform(0.5, 3.0, (h, w)).astype(np.float32)
                n = rng.normal(size=(h, w, 3)).astype(np.float32)
                if w > 2:
                    d[:, 0] = d[:, -1] = 0                  # sky at the borders
                    n[0, :] = (1, 0, 0)                     # grazing: normal ⟂ view
                cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=w, height=h)
                for dd in (d, np.zeros_like(d)):            # … and sky everywhere
                    a = ao.render_arrays(dd, n, cam)
                    assert np.all(np.isfinite(a)) and a.min() >= 0 and a.max() <= 1, (h, w)
                    assert np.all(a[dd == 0] == 1), (method, backend, h, w)
                    if method == "deepao":
                        np.testing.assert_allclose(a, torch_ao(model[0], dd, n, 0.5),
                                                   atol=ATOL_MODEL)
        finally:
            ao.release()
