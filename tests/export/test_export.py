"""Export and generated-GLSL parity: every op against its PyTorch op, the whole model on every
backend against PyTorch, the loader's error paths — through the parity helper of
``tests/parity.py``, at its tolerances."""

import struct

from collections import Counter

import numpy as np
import pytest

from parity import (ATOL_MODEL, assert_close, check_intermediates, check_numpy_ops,
                    gbuffer_like, random_model, torch_ao)

from deepao.engine.context import info
from deepao.engine.errors import InputError
from deepao.engine.inference import plan, reference as ref
from deepao.engine.inference.runtime import NeuralAO
from deepao.engine import format as fmt
from deepao.model_export.freeze import freeze, pack_conv
from deepao.training.model import UNetConfig


# ------------------------------------------------------------------- per-op references
def test_pack_conv_column_major(rng):
    w = rng.normal(size=(6, 5, 3, 3)).astype(np.float32).astype(np.float64)
    b = rng.normal(size=6).astype(np.float32).astype(np.float64)
    packed = pack_conv(w, b, [3, 2]).astype(np.float64)
    og, ig = 2, 2
    m = packed[:9 * og * ig * 4].reshape(9, og, ig, 4, 4)
    # tap (ky=2, kx=0) = t 6; out channel 5 = group 1 lane 1; input channel 4 = part 2 lane 1
    assert m[6, 1, 1, 1, 1] == w[5, 4, 2, 0]
    assert m[6, 0, 0, 2, 3] == w[3, 2, 2, 0]          # column = input lane, row = output lane
    assert np.all(m[:, :, 0, 3, :] == 0)             # part 1 has 3 channels: lane 3 is zero
    assert np.allclose(packed[9 * og * ig * 4:].reshape(-1)[:6], b)


@pytest.mark.parametrize("shape", [(1, 1), (6, 5), (9, 14)])
def test_numpy_ops_match_torch(rng, shape):
    check_numpy_ops(rng, *shape)


@pytest.fixture(scope="module")
def default_model():
    m = random_model()
    return m, freeze(m)


@pytest.mark.parametrize("backend,fused", [("compute", True), ("compute", False),
                                           ("fragment", True), ("fragment", False)])
def test_every_intermediate_matches_reference(egl_ctx, default_model, backend, fused, rng):
    """Unfused: each op's GLSL output against its numpy (PyTorch-checked) reference."""
    m, fm = default_model
    d, n = gbuffer_like(rng, 21, 35)
    nao = NeuralAO(egl_ctx, fm, backend, fused, keep_intermediates=True)
    try:
        check_intermediates(nao, fm, d, n, 0.7, what=backend)
    finally:
        nao.release()


def _check_slots(passes, textures, slots, staged):
    """No pass writes a texture that a tensor still needed (read by this or a later pass)
    holds; ``staged``: a compute pass may write the texture of a tensor that only it still
    reads (a fragment pass never: it samples while it writes)."""
    last = {}
    for k, p in enumerate(passes):
        for _, t in p.samplers:
            last[t] = k
    written = []
    for k, p in enumerate(passes):
        outs = [t for t in p.outputs if t in textures]
        assert len({slots[t] for t in outs}) == len(outs), f"pass {k}: outputs share a texture"
        for t in outs:
            for u in written:
                if u != t and slots[u] == slots[t] and u in last:
                    ok = last[u] < k or (staged and last[u] == k and "compute" in p.shaders)
                    assert ok, f"pass {k} writes {t} over {u}, read until pass {last[u]}"
                    assert textures[u] == textures[t]
            written.append(t)


@pytest.mark.parametrize("backend,fused", [("compute", True), ("compute", False),
                                           ("fragment", True), ("fragment", False)])
def test_shared_textures_same_bits_less_memory(egl_ctx, default_model, backend, fused, rng):
    """Tensors share textures by lifetime: the same output bits as one texture per tensor,
    fewer bytes, and no pass overwrites a tensor a later pass (or, unstaged, it) still reads."""
    from deepao.engine.inference.runtime import texture_slots
    m, fm = default_model
    d, n = gbuffer_like(rng, 37, 45)
    for store in (("image", "buffer") if backend == "compute" else ("image",)):
        own = NeuralAO(egl_ctx, fm, backend, fused, store=store, keep_intermediates=True)
        shared = NeuralAO(egl_ctx, fm, backend, fused, store=store)
        try:
            staged = store == "buffer"
            slots = texture_slots(shared.pack.passes, shared.pack.textures, staged)
            _check_slots(shared.pack.passes, shared.pack.textures, slots, staged)
            assert np.array_equal(shared.run_arrays(d, n, 0.7), own.run_arrays(d, n, 0.7)), \
                f"{backend} fused={fused} store={store}"
            saves = len(set(slots.values())) < len(slots)
            # a fused U-Net's skips live until the up path reads them: only staged passes
            # (or the unfused chain's short-lived tensors) free textures for later ones
            assert saves or (fused and not staged), f"{backend} fused={fused} {store}"
            if not saves:
                assert shared.intermediate_bytes() == own.intermediate_bytes()
                continue
            assert shared.intermediate_bytes() < own.intermediate_bytes(), store
            shared_key = next(t for t in slots if list(slots.values()).count(slots[t]) > 1)
            with pytest.raises(InputError, match="keep_intermediates=True"):
                shared.read_tensor(*shared_key.rsplit(":", 1))
        finally:
            own.release()
            shared.release()


def test_a_prior_models_classical_passes_share_no_texture_they_read(egl_ctx, rng):
    """A prior model's prior passes are fragment passes even in a staged compute pack: the
    denoise must not write the raw prior it samples (shared and own textures, same bits)."""
    from deepao.engine.inference.runtime import texture_slots
    m = random_model(UNetConfig(prior={"method": "gtao", "preset": "low"}), seed=3)
    fm = freeze(m)
    d, n = gbuffer_like(rng, 30, 41)
    own = NeuralAO(egl_ctx, fm, "compute", store="buffer", keep_intermediates=True)
    shared = NeuralAO(egl_ctx, fm, "compute", store="buffer")
    try:
        slots = texture_slots(shared.pack.passes, shared.pack.textures, True)
        _check_slots(shared.pack.passes, shared.pack.textures, slots, True)
        assert slots["prior"] != slots["prior_raw"]
        a, b = (x.run_arrays(d, n, 0.7, fov_y=55.0) for x in (shared, own))
        assert np.array_equal(a, b)
    finally:
        own.release()
        shared.release()


def test_texture_slots_rules():
    """The lifetime rule on a hand-made chain of compute passes: a -> b -> c, with a also
    read by c's pass; the same chain as fragment passes never writes what it reads."""
    from types import SimpleNamespace
    from deepao.engine.inference.runtime import texture_slots

    def P(kind="compute", **k):
        return SimpleNamespace(shaders={kind: ""}, **k)
    tex = {t: {"level": 0, "format": "rgba32f"} for t in "abcd"}
    passes = [P(samplers=[], outputs=["a"]), P(samplers=[("s", "a")], outputs=["b"]),
              P(samplers=[("s", "b"), ("t", "a")], outputs=["c"]),
              P(samplers=[("s", "c")], outputs=["d", "ao"])]
    frag = [P("fragment", samplers=p.samplers, outputs=p.outputs) for p in passes]
    assert texture_slots(frag, tex, staged=True)["c"] != texture_slots(frag, tex, True)["a"]
    unstaged = texture_slots(passes, tex, staged=False)
    staged = texture_slots(passes, tex, staged=True)
    # unstaged: c may not take a's or b's texture (its pass reads them); d takes a's
    assert len({unstaged[t] for t in "abc"}) == 3 and unstaged["d"] == unstaged["a"]
    # staged: c takes a's texture (read only by c's own pass, before the copy writes it)
    assert staged["c"] == staged["a"] and staged["b"] != staged["a"]
    for slots, st in ((unstaged, False), (staged, True)):
        _check_slots(passes, tex, slots, st)
    # another level or format never shares
    tex2 = dict(tex, d={"level": 1, "format": "rgba32f"})
    assert texture_slots(passes, tex2, staged=False)["d"] not in \
        {unstaged[t] for t in "abc"}
    tex3 = dict(tex, d={"level": 0, "format": "rgba32f", "size": "image"})
    assert texture_slots(passes, tex3, staged=False)["d"] not in \
        {unstaged[t] for t in "abc"}


@pytest.mark.parametrize("backend,fused", [("compute", True), ("compute", False),
                                           ("fragment", True), ("fragment", False)])
@pytest.mark.parametrize("size", [(1, 1), (17, 9), (187, 333), (64, 64)])
def test_whole_model_matches_torch(egl_ctx, default_model, backend, fused, size, rng):
    m, fm = default_model
    d, n = gbuffer_like(rng, *size)
    nao = NeuralAO(egl_ctx, fm, backend, fused)
    try:
        assert_close(nao.run_arrays(d, n, 0.7), torch_ao(m, d, n, 0.7), ATOL_MODEL,
                     what=f"{backend} fused={fused} {size}")
    finally:
        nao.release()


@pytest.mark.parametrize("kernel", ["tile", "winograd", "lerp"])
@pytest.mark.parametrize("fused", [True, False])
def test_kernel_variants_match_torch(egl_ctx, default_model, fused, kernel, rng):
    """The 3×3 conv kernel variants — shared-memory tiles (one (8 + 2)² tile per work group),
    Winograd F(2×2, 3×3) on 2×2 blocks, and lerp (upsampled inputs interpolated in the shader
    from unfiltered coarse texels, in pixel blocks and one pixel an invocation) — give torch's
    AO at odd sizes (partial work groups and blocks, padding, edge clamping), fused and
    unfused; other targets, weights and blocks refuse them."""
    from deepao.engine.inference import codegen
    m, fm = default_model
    marker = {"tile": "barrier();", "winograd": "vec4 v0_3_3 =",
              "lerp": "ivec2 m0 = p0 >> 1;"}[kernel]
    for size in ((1, 1), (17, 9), (131, 77)):
        d, n = gbuffer_like(rng, *size)
        nao = NeuralAO(egl_ctx, fm, "compute", fused, kernel=kernel)
        try:
            srcs = "".join(p.shaders["compute"] for p in nao.pack.passes)
            # unfused, an upsample is a pass of its own: the lerp kernel's convs are direct
            assert (marker in srcs) == (fused or kernel != "lerp")
            assert_close(nao.run_arrays(d, n, 0.7), torch_ao(m, d, n, 0.7), ATOL_MODEL,
                         what=f"{kernel} {size}")
        finally:
            nao.release()
    p = plan.fused_plan(fm)[0]
    wrong_block = {"tile": 2, "winograd": 4, "lerp": 3}[kernel]
    for kw in ({"target": "fragment"}, {"target": "compute", "weights": "ubo"},
               {"target": "compute", "block": wrong_block}):
        with pytest.raises(ValueError, match="kernel|block"):
            codegen.generate(p, fm, kernel=kernel, **kw)
    with pytest.raises(ValueError, match="kernel="):
        codegen.generate(p, fm, "compute", kernel="fft")


def test_lerp_in_an_unblocked_wide_pass_matches_torch(egl_ctx, rng):
    """Lerp where a wide pass runs one pixel an invocation (the shipped up widths' up1: 9 coarse
    texels shared by the 9 taps, each blended by the pixel's parity): torch's AO at odd sizes."""
    from deepao.engine.inference.pack import build_pack
    m = random_model(UNetConfig(up_widths=(32, 16, 4, 2)), seed=3)
    fm = freeze(m)
    wide = [p for p in build_pack(fm, "compute").passes if p.name == "conv_up1_conv"]
    assert wide and wide[0].block == 1
    assert "texelFetch(t_up0_0, clamp(pm + ivec2(-1, -1)" in wide[0].shaders["compute"]
    for size in ((1, 1), (19, 11), (70, 45)):
        d, n = gbuffer_like(rng, *size)
        nao = NeuralAO(egl_ctx, fm, "compute", kernel="lerp")
        try:
            assert_close(nao.run_arrays(d, n, 0.7), torch_ao(m, d, n, 0.7), ATOL_MODEL,
                         what=f"lerp wide {size}")
        finally:
            nao.release()


def test_lerp_weights_are_torch_bilinear_upsampling():
    """The lerp kernel's per-column cells and weights (patch column k at fine position
    p0 − 1 + k, cells from m0 − 1 = p0 / 2 − 1) are PyTorch's bilinear ×2 upsampling
    (align_corners=False) of a row with edge-clamped cells, at every block position."""
    import torch
    from deepao.engine.inference.codegen import _lerp_axis
    r = np.random.default_rng(5)
    c = r.normal(size=8)
    want = torch.nn.functional.interpolate(torch.tensor(c)[None, None, None], scale_factor=(1, 2),
                                           mode="bilinear", align_corners=False)[0, 0, 0].numpy()
    for block in (2, 4):
        for p0 in range(0, 16, block):
            cells = c[np.clip(np.arange(p0 // 2 - 1, p0 // 2 + block // 2 + 1), 0, 7)]
            for k in range(block + 2):
                q = p0 - 1 + k
                if 0 <= q < 16:
                    a, b, wa, wb = _lerp_axis(k)
                    assert wa + wb == 1.0
                    np.testing.assert_allclose(wa * cells[a] + wb * cells[b], want[q],
                                               atol=1e-12, err_msg=f"{block} {p0} {k}")


def test_winograd_transform_is_the_direct_conv():
    """Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A is the 2×2 block of the 3×3 correlation of d with g."""
    from deepao.engine.inference.codegen import WINO_AT, WINO_BT, WINO_G
    r = np.random.default_rng(3)
    d, g = r.normal(size=(4, 4)), r.normal(size=(3, 3))
    y = WINO_AT @ ((WINO_G @ g @ WINO_G.T) * (WINO_BT @ d @ WINO_BT.T)) @ WINO_AT.T
    direct = np.array([[np.sum(d[i:i + 3, j:j + 3] * g) for j in range(2)] for i in range(2)])
    np.testing.assert_allclose(y, direct, atol=1e-12)


@pytest.mark.parametrize("backend", ["compute", "fragment"])
@pytest.mark.parametrize("size", [(17, 9), (64, 64)])
def test_ubo_weights_match_torch(egl_ctx, default_model, backend, size, rng):
    """The uniform-block weight path (tap loops, no literals) stays a working option."""
    m, fm = default_model
    d, n = gbuffer_like(rng, *size)
    nao = NeuralAO(egl_ctx, fm, backend, weights="ubo")
    try:
        assert all(p.weights for p in nao.pack.passes if p.name.startswith("conv"))
        assert_close(nao.run_arrays(d, n, 0.7), torch_ao(m, d, n, 0.7), ATOL_MODEL,
                     what=f"{backend} ubo {size}")
    finally:
        nao.release()


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("size", [(1, 1), (17, 9), (40, 24)])
def test_image_and_buffer_stores_agree(egl_ctx, default_model, fused, size, rng):
    """Storage-buffer outputs copied into the textures give the image path's bits (fp32,
    direct kernel, the default), in both row orders; the Winograd kernel within 1e-6 (LLVM
    contracts its transforms' sums into FMAs differently in the two shaders: ~1 ulp); with
    fp16 both stay within the fp16 tolerance of the reference that emulates fp16 storage.
    "auto" takes the buffer path on llvmpipe only."""
    from deepao.engine.context import info
    m, fm = default_model
    d, n = gbuffer_like(rng, *size)
    for fp16, kernel in ((False, "direct"), (False, "lerp"), (False, "winograd"),
                         (True, "auto")):
        a = NeuralAO(egl_ctx, fm, "compute", fused, fp16, store="image", kernel=kernel)
        b = NeuralAO(egl_ctx, fm, "compute", fused, fp16, store="buffer", kernel=kernel)
        try:
            assert (a.pack.store, b.pack.store) == ("image", "buffer")
            assert "imageStore" not in "".join(p.shaders["compute"] for p in b.pack.passes)
            for flip in (False, True):
                dt = egl_ctx.texture(size[::-1], 1, np.ascontiguousarray(d, "f4"), dtype="f4")
                nt = egl_ctx.texture(size[::-1], 3, np.ascontiguousarray(n, "f4"), dtype="f4")
                ra = np.frombuffer(a.run(dt, nt, 0.7, flip_y=flip).read(), "f4").copy()
                rb = np.frombuffer(b.run(dt, nt, 0.7, flip_y=flip).read(), "f4").copy()
                dt.release()
                nt.release()
                if fp16:
                    stored = {p.output for p in a.passes if p.output != "ao"}
                    want = ref.run(fm, d[::-1] if flip else d, n[::-1] if flip else n, 0.7,
                                   fp16_tensors=stored)
                    want = (want[::-1] if flip else want).ravel()
                    assert_close(ra, want, 5e-3, what=f"image fp16 flip={flip}")
                    assert_close(rb, want, 5e-3, what=f"buffer fp16 flip={flip}")
                elif kernel in ("direct", "lerp"):
                    assert np.array_equal(ra, rb), f"{kernel} fused={fused} {size} flip={flip}"
                else:
                    assert_close(rb, ra, 1e-6, what=f"winograd fused={fused} flip={flip}")
            # staging is counted, each shared texture once
            unique = {id(t): t for t in b._tensors.values()}.values()
            assert b._staging and b.intermediate_bytes() == \
                sum(b._texture_bytes(t) for t in unique) + sum(x.size for x in b._staging)
        finally:
            a.release()
            b.release()
    auto = NeuralAO(egl_ctx, fm, "compute")
    frag = NeuralAO(egl_ctx, fm, "fragment")
    assert auto.pack.store == ("buffer" if info(egl_ctx).cpu_rasteriser else "image")
    assert frag.pack.store == "image"
    auto.release()
    frag.release()
    with pytest.raises(InputError, match="store='ssbo'"):
        NeuralAO(egl_ctx, fm, "compute", store="ssbo")


@pytest.mark.parametrize("kernel", ["direct", "lerp", "tile", "winograd"])
def test_image_reads_match_torch_and_texture_reads(egl_ctx, kernel, rng):
    """reads="image" (the unfiltered reads as imageLoad from read-only image units) gives
    torch's AO at odd sizes with every kernel, fused and unfused, fp32 and fp16 storage, and
    the texture reads' bits, with the R32F host depth and prior loaded as images too; image
    reads are the default on a CPU rasteriser."""
    m = random_model(UNetConfig(prior={"method": "gtao", "preset": "low"}), seed=5)
    fm = freeze(m)
    # (llvmpipe compiles each shader again per size class: so few sizes, and unfused and
    # fp16 with the two kernels that differ in how they read)
    configs = [(True, False, ((1, 1), (61, 38)))]
    if kernel in ("direct", "lerp"):
        configs += [(False, False, ((17, 9),)), (True, True, ((17, 9),))]
    for fused, fp16, sizes in configs:
        a = NeuralAO(egl_ctx, fm, "compute", fused, fp16, kernel=kernel, reads="texture")
        b = NeuralAO(egl_ctx, fm, "compute", fused, fp16, kernel=kernel, reads="image")
        try:
            assert not any(p.images for p in a.passes)
            net = [p for p in b.passes if not p.classical]
            assert any(p.images for p in net)
            for p in net:       # one binding each, clear of the 8 output units
                bindings = [x[2] for x in p.images]
                assert len(set(bindings)) == len(bindings) and min(bindings, default=8) >= 8
                # no tensor group is both sampled and loaded in one pass
                assert not {t for _, t in p.samplers} & {t for _, t, _ in p.images}
                # a pass reading the host depth loads it (and the prior) as an image
                if p.has_input:
                    assert {"input:depth"} <= {t for _, t, _ in p.images}
                    assert "input:depth" not in {t for _, t in p.samplers}
                    assert "input:normal" in {t for _, t in p.samplers}
            for size in sizes:
                d, n = gbuffer_like(rng, *size)
                prior = rng.uniform(0.2, 1.0, d.shape).astype(np.float32)
                ra = a.run_arrays(d, n, 0.7, prior=prior)
                rb = b.run_arrays(d, n, 0.7, prior=prior)
                what = f"{kernel} fused={fused} fp16={fp16} {size}"
                if not fp16:
                    assert_close(rb, torch_ao(m, d, n, 0.7, prior=prior), ATOL_MODEL, what=what)
                assert np.array_equal(rb, ra), what
        finally:
            a.release()
            b.release()
    default = NeuralAO(egl_ctx, fm, "compute")
    assert any(p.images for p in default.passes) == info(egl_ctx).cpu_rasteriser
    default.release()
    with pytest.raises(InputError, match="reads='image' needs the compute backend"):
        NeuralAO(egl_ctx, fm, "fragment", reads="image")
    with pytest.raises(InputError, match="reads='sampler': expected one of auto, texture, image"):
        NeuralAO(egl_ctx, fm, "compute", reads="sampler")


def test_image_reads_sample_host_textures_that_are_not_r32f(egl_ctx, rng, monkeypatch):
    """reads="image" loads an R32F host depth and prior as images; an R16F one (which an
    r32f image may not read) runs the same passes sampling it instead, and an R32F one after
    it goes back to loading: the same bits as texture reads throughout. reads="auto" reads
    textures where a pass would need more image uniforms than a CPU rasteriser has."""
    from deepao.engine.inference import runtime
    m = random_model(UNetConfig(prior={"method": "gtao", "preset": "low"}), seed=5)
    fm = freeze(m)
    if info(egl_ctx).cpu_rasteriser:
        monkeypatch.setattr(runtime, "CPU_IMAGE_UNIFORMS", 1)
        few = NeuralAO(egl_ctx, fm, "compute")
        assert not any(p.images for p in few.passes)
        few.release()
        monkeypatch.undo()
    a = NeuralAO(egl_ctx, fm, "compute", reads="texture")
    b = NeuralAO(egl_ctx, fm, "compute", reads="image")
    h, w = 9, 17
    d, n = gbuffer_like(rng, h, w)
    prior = rng.uniform(0.2, 1.0, d.shape).astype(np.float32)
    d = d.astype(np.float16).astype(np.float32)      # values an R16F texture holds exactly
    tex = {dt: egl_ctx.texture((w, h), 1, d.astype(np.float16 if dt == "f2" else np.float32)
                               .tobytes(), dtype=dt) for dt in ("f4", "f2")}
    nt = egl_ctx.texture((w, h), 3, n.astype(np.float32).tobytes(), dtype="f4")
    pts = {dt: egl_ctx.texture((w, h), 1, prior.astype(np.float16 if dt == "f2" else
                                                        np.float32).tobytes(), dtype=dt)
           for dt in ("f4", "f2")}
    try:
        def ao(nao, dt, pt):
            return np.frombuffer(nao.run(tex[dt], nt, 0.7, prior_tex=pts[pt]).read(),
                                 np.float32).copy()

        def loads_host(nao):
            return any(t == "input:depth" for p in nao.passes for _, t, _ in p.images or [])
        for dt, pt, loads in (("f4", "f4", True), ("f2", "f4", False), ("f4", "f2", False),
                              ("f4", "f4", True)):
            got = ao(b, dt, pt)
            assert loads_host(b) == loads, (dt, pt)
            assert np.array_equal(got, ao(a, dt, pt)), (dt, pt)
    finally:
        for t in list(tex.values()) + list(pts.values()) + [nt]:
            t.release()
        a.release()
        b.release()


def test_literal_weights_and_blocks(default_model):
    """Literal weights parse back to the same float32; the thin full/half-resolution convs run
    in 4×4 blocks, level 2 in 2×2 ones (so the parity tests above exercise blocks at odd
    sizes), the deepest level in none; no literal pass needs a uniform block."""
    from deepao.engine.inference import codegen
    from deepao.engine.inference.pack import build_pack
    scales = 10.0 ** np.arange(-20, 20, 0.04)
    vals = np.concatenate([np.random.default_rng(1).normal(size=1000) * scales,
                           [1e-38, -3.4e38, 2.0 ** -126, 1.0, -0.0]]).astype(np.float32)
    for v in vals:
        assert np.float32(codegen._lit(v)) == v, (v, codegen._lit(v))
    with pytest.raises(ValueError, match="non-finite"):
        codegen._lit(np.inf)
    _, fm = default_model
    pk = build_pack(fm, "compute", kernel="direct")
    blocks = {p.name: (p.block, p.dispatch) for p in pk.passes}
    assert blocks["conv_down0_conv"] == (4, 0) and blocks["conv_up3_conv"] == (4, "image")
    assert blocks["conv_down2_conv"] == (2, 2)
    assert all(b == 1 for b, lvl in blocks.values() if lvl == fm.graph.levels - 1), blocks
    assert all(p.weights is None for p in pk.passes) and pk.blob == b""
    assert all(p.block == 1 for p in build_pack(fm, "fragment").passes)
    # the default kernel ("auto") is lerp with literal weights, direct otherwise; Winograd runs
    # every compute 3×3 conv in 2×2 blocks
    auto = build_pack(fm, "compute")
    lerp = build_pack(fm, "compute", kernel="lerp")
    assert [p.shaders for p in auto.passes] == [p.shaders for p in lerp.passes]
    assert [p.shaders for p in auto.passes] != [p.shaders for p in pk.passes]
    assert [p.block for p in lerp.passes] == [p.block for p in pk.passes]
    ubo = build_pack(fm, "compute", weights="ubo")
    assert [p.shaders for p in ubo.passes] == \
        [p.shaders for p in build_pack(fm, "compute", weights="ubo", kernel="direct").passes]
    wino = build_pack(fm, "compute", kernel="winograd")
    conv3 = [p for p in wino.passes if "vec4 v0_3_3 =" in p.shaders["compute"]]
    assert conv3 and all(p.block == 2 for p in conv3)
    with pytest.raises(ValueError, match="block"):
        codegen.generate(plan.fused_plan(fm)[0], fm, "fragment", block=2)
    with pytest.raises(ValueError, match="block"):
        codegen.generate(plan.fused_plan(fm)[0], fm, "compute", block=3)


def test_osmesa_compute_matches_torch(ctx, default_model, rng):
    m, fm = default_model
    if ctx.version_code < 430:
        pytest.skip("compute shaders not supported")
    d, n = gbuffer_like(rng, 19, 23)
    nao = NeuralAO(ctx, fm, "compute")
    try:
        assert_close(nao.run_arrays(d, n, 2.0), torch_ao(m, d, n, 2.0), ATOL_MODEL)
    finally:
        nao.release()


@pytest.mark.parametrize("cfg", [UNetConfig(widths=(8, 12, 20), slope=0.1, output="sigmoid"),
                                 UNetConfig(up_widths=(32, 16, 8, 4)),
                                 UNetConfig(widths=(4, 6), up_widths=(5, 3)),
                                 UNetConfig(widths=(4, 8), depth_encoding="log")])
def test_changed_config_needs_no_code_change(egl_ctx, rng, cfg):
    m = random_model(cfg, seed=3)
    fm = freeze(m)
    d, n = gbuffer_like(rng, 30, 41)
    for backend in ("compute", "fragment"):
        nao = NeuralAO(egl_ctx, fm, backend)
        try:
            assert_close(nao.run_arrays(d, n, 1.3), torch_ao(m, d, n, 1.3), ATOL_MODEL)
        finally:
            nao.release()


def test_fragment_splits_under_small_limits(egl_ctx, default_model, rng):
    m, fm = default_model
    lim = plan.Limits(max_outputs=2, max_textures=6, max_ubo_bytes=16384)
    nao = NeuralAO(egl_ctx, fm, "fragment", fused=True, limits=lim)
    try:
        assert nao.n_passes > 8
        assert any(p.partial_in for p in nao.passes)
        d, n = gbuffer_like(rng, 20, 20)
        assert_close(nao.run_arrays(d, n, 0.7), torch_ao(m, d, n, 0.7), ATOL_MODEL)
    finally:
        nao.release()


def test_fused_plan_dispatch_count(default_model):
    _, fm = default_model
    p = plan.fused_plan(fm)
    # one pass per conv (head fused, pooling and upsampling read inside); at most 3 per level
    assert len(p) == 2 * fm.graph.levels and all(q.conv is not None for q in p)
    assert any(s.kind == "up_pool" for q in p for s in q.sources)
    per_level = Counter(q.level for q in p)
    assert max(per_level.values()) <= 3, per_level
    assert p[-1].output == "ao" and p[-1].head is not None


@pytest.mark.parametrize("cfg", [UNetConfig(), UNetConfig(widths=(8, 16, 32, 64)),
                                 UNetConfig(prior={"method": "gtao", "preset": "low"},
                                            up_widths=(32, 16, 4, 2))])
def test_macs_per_pixel_count_the_torch_convs(cfg):
    """The graph's MAC/pixel equals the multiply-adds torch's convs run on a 64×64 input (the
    1×1 head runs through ``model.conv1x1``, not the module: counted from its weight)."""
    import torch
    m = random_model(cfg)
    macs = []

    def hook(mod, inp, out):
        macs.append(out.numel() * mod.in_channels * mod.kernel_size[0] * mod.kernel_size[1])
    hooks = [c.register_forward_hook(hook) for c in m.modules()
             if isinstance(c, torch.nn.Conv2d)]
    d, n = gbuffer_like(np.random.default_rng(0), 64, 64)
    torch_ao(m, d, n, 1.0, None if cfg.prior is None else np.ones((64, 64), np.float32))
    for h in hooks:
        h.remove()
    head = m.head.in_channels
    assert freeze(m).graph.macs_per_pixel() == pytest.approx(sum(macs) / 64 ** 2 + head,
                                                            rel=1e-12)


def test_fragment_sources_are_glsl_140(default_model):
    from deepao.engine.inference import codegen
    _, fm = default_model
    for p in plan.fused_plan(fm):
        fs = codegen.generate(p, fm, "fragment").shaders["fragment"]
        assert fs.startswith("#version 140") and "imageStore" not in fs


# ------------------------------------------------------------------------- file format
def test_round_trip_and_errors(tmp_path, default_model):
    _, fm = default_model
    p = tmp_path / "m.deepao"
    fmt.save(p, fm)
    back = fmt.load(p)
    assert np.array_equal(back.weights, fm.weights)
    data = p.read_bytes()

    def bad(blob, match):
        q = tmp_path / "bad.deepao"
        q.write_bytes(blob)
        with pytest.raises(InputError, match=match):
            fmt.load(q)

    bad(data[:100], "checksum|truncated")
    bad(b"NOTAMODEL" + data[9:], "bad magic")
    bad(data[:8] + struct.pack("<I", 99) + data[12:], "version 99")
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x40
    bad(bytes(flipped), "checksum")
    with pytest.raises(InputError, match="does not exist"):
        fmt.load(tmp_path / "none.deepao")


def test_unknown_op_rejected(tmp_path, default_model):
    import copy
    _, fm = default_model
    g = copy.deepcopy(fm.graph)
    g.ops[3].kind = "swish"
    fmt.save(tmp_path / "u.deepao", fmt.FrozenModel(g, fm.weights, {}))
    with pytest.raises(InputError, match="unknown kind 'swish'"):
        fmt.load(tmp_path / "u.deepao")


def test_unknown_depth_encoding_rejected(tmp_path, default_model):
    import copy
    _, fm = default_model
    g = copy.deepcopy(fm.graph)
    g.norm["depth_encoding"] = "sqrt"
    fmt.save(tmp_path / "e.deepao", fmt.FrozenModel(g, fm.weights, {}))
    with pytest.raises(InputError, match="depth_encoding 'sqrt'"):
        fmt.load(tmp_path / "e.deepao")


def test_batchnorm_folded_in_float64(default_model, rng):
    m, fm = default_model
    d, n = gbuffer_like(rng, 16, 16)
    assert_close(ref.run(fm, d, n, 0.5), torch_ao(m, d, n, 0.5), 1e-6)


def test_fp16_storage_matches_fp16_reference(egl_ctx, default_model, rng):
    m, fm = default_model
    d, n = gbuffer_like(rng, 40, 24)
    for backend in ("compute", "fragment"):
        nao = NeuralAO(egl_ctx, fm, backend, fused=True, fp16=True)
        try:
            stored = {p.output for p in nao.passes if p.output != "ao"}
            want = ref.run(fm, d, n, 0.7, fp16_tensors=stored)
            assert_close(nao.run_arrays(d, n, 0.7), want, 5e-3, what=f"{backend} fp16")
        finally:
            nao.release()


def test_compute_on_old_context_is_a_clear_error(default_model):
    class Old:
        version_code = 330
    with pytest.raises(InputError, match="compute backend needs OpenGL >= 4.3.*fragment"):
        NeuralAO(Old(), default_model[1], "compute")


def test_real_gbuffer_512(egl_ctx, default_model):
    """A real G-buffer (procedural room) at 512²: every backend against PyTorch."""
    from deepao.engine.camera import Camera
    from deepao.engine.gbuffer import render_gbuffer
    from deepao.engine.procedural import SceneSpec, generate
    m, fm = default_model
    scene = generate(SceneSpec("room", 8))
    lo, hi = scene.bounds()
    cam = Camera(eye=tuple(lo + (hi - lo) * [0.2, 0.5, 0.8]), target=tuple((lo + hi) / 2),
                 width=512, height=512, near=0.01, far=100)
    gb = render_gbuffer(egl_ctx, scene, cam)
    want = torch_ao(m, gb.depth, gb.normal, 0.5)
    for backend, fused in (("compute", True), ("compute", False), ("fragment", True),
                           ("fragment", False)):
        nao = NeuralAO(egl_ctx, fm, backend, fused)
        try:
            assert_close(nao.run_arrays(gb.depth, gb.normal, 0.5), want, ATOL_MODEL,
                         what=f"{backend} fused={fused} 512²")
        finally:
            nao.release()


@pytest.mark.parametrize("target", ["compute", "fragment"])
def test_pack_round_trip_runs_the_same(egl_ctx, default_model, tmp_path, target, rng):
    from deepao.engine.inference.pack import build_pack, load_pack, save_pack
    m, fm = default_model
    store = "buffer" if target == "compute" else "image"
    save_pack(build_pack(fm, target, store=store), tmp_path / "p")
    assert load_pack(tmp_path / "p").store == store
    doc = (tmp_path / "p" / "pack.json").read_text()
    (tmp_path / "p" / "pack.json").write_text(doc.replace(f'"store": "{store}"', '"store": "x"'))
    with pytest.raises(InputError, match="store 'x'"):
        load_pack(tmp_path / "p")
    (tmp_path / "p" / "pack.json").write_text(doc)
    d, n = gbuffer_like(rng, 33, 20)
    a = NeuralAO(egl_ctx, tmp_path / "p")
    b = NeuralAO(egl_ctx, fm, target)
    try:
        assert np.array_equal(a.run_arrays(d, n, 0.7), b.run_arrays(d, n, 0.7))
    finally:
        a.release()
        b.release()
    (tmp_path / "p" / "pass_00_conv_down0_conv.comp").write_text("x") if target == "compute" \
        else (tmp_path / "p" / "pass_00_conv_down0_conv.frag").write_text("x")
    with pytest.raises(InputError, match="checksum"):
        load_pack(tmp_path / "p")
    (tmp_path / "p" / "weights.bin").write_bytes(b"1234")
    with pytest.raises(InputError, match="weights.bin: 4 bytes"):
        load_pack(tmp_path / "p")


def test_two_turns_match_torch(egl_ctx, rng):
    """turns=2 (the network a second time on the view mirrored left to right, the mean of
    both) gives torch's forward(turns=2) at odd sizes on both backends, with the host's rows
    either way up (flip_y), and differs from one turn, which stays torch's one turn after it."""
    import torch
    m = random_model(UNetConfig(prior={"method": "gtao", "preset": "low"}), seed=7)
    with torch.no_grad():       # a head that reads the network, not only the prior (its init)
        m.head.weight.normal_(0.0, 0.5)
    fm = freeze(m)
    for backend in ("compute", "fragment"):
        nao = NeuralAO(egl_ctx, fm, backend)
        try:
            for size in ((17, 9), (61, 38)):
                d, n = gbuffer_like(rng, *size)
                prior = rng.uniform(0.2, 1.0, d.shape).astype(np.float32)
                want = torch_ao(m, d, n, 0.7, prior=prior, turns=2)
                what = f"{backend} {size} two turns"
                assert_close(nao.run_arrays(d, n, 0.7, prior=prior, turns=2), want, ATOL_MODEL,
                             what=what)
                one = nao.run_arrays(d, n, 0.7, prior=prior)
                assert_close(one, torch_ao(m, d, n, 0.7, prior=prior), ATOL_MODEL, what=what)
                assert np.abs(one - want).max() > 10 * ATOL_MODEL, what
                # GL layout: row 0 at the bottom
                h, w = d.shape
                tex = [egl_ctx.texture((w, h), c, np.ascontiguousarray(a[::-1]).tobytes(),
                                       dtype="f4") for a, c in ((d, 1), (n, 3), (prior, 1))]
                try:
                    out = nao.run(tex[0], tex[1], 0.7, flip_y=True, prior_tex=tex[2], turns=2)
                    got = np.frombuffer(out.read(), np.float32).reshape(h, w)[::-1]
                    assert_close(got, want, ATOL_MODEL, what=what + " flip_y")
                finally:
                    for t in tex:
                        t.release()
            with pytest.raises(InputError, match="turns must be 1 or 2"):
                nao.run_arrays(d, n, 0.7, prior=prior, turns=3)
        finally:
            nao.release()
    with pytest.raises(InputError, match="turns must be 1 or 2"):
        m(torch.ones(1, 1, 4, 4), torch.zeros(1, 3, 4, 4), torch.ones(1),
          torch.ones(1, 1, 4, 4), turns=True)
