"""Renders a planned :class:`~deepao.engine.inference.plan.Pass` into GLSL source:
:func:`generate` returns the same pass with its program's fields filled (one pass
representation from the planner through packs to the runtime).

The scaffolding lives in ``glsl/nn_compute.glsl`` / ``glsl/nn_fragment.glsl`` (with the fetch
helpers of ``glsl/nn_common.glsl``); this module writes only what depends on the graph: the
declarations of the pass's textures, sizes, weights and outputs, and its body. Weights are one
mat4 per (tap, out-group, in-group), columns = input channels: by default written into the code
as literals (``acc += vec4(w…) * x.x; …``; zero weights — padding lanes — left out by writing
only the nonzero rows, ``acc.xy += vec2(…) * x.x``; taps unrolled), or (``weights="ubo"``)
indexed in the pass's uniform block in a tap loop (``acc += W[t * stride + k] * x``). Nothing
here touches GL: the source can be generated and inspected with no device (set
``DEEPAO_DUMP_SHADERS=DIR`` to dump it).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from deepao.engine import shader_source
from deepao.engine.errors import InputError
from deepao.engine.format import FrozenModel

from .plan import Pass, tensor_texture

def weight_mat4(model: FrozenModel, op, tap: int, out_group: int, in_group: int) -> np.ndarray:
    """The 4 columns (one vec4 of 4 outputs per input channel) of one packed weight mat4."""
    g = model.graph
    og, ig = g.tensor(op.output).groups, g.input_groups(op)
    k = ((tap * og + out_group) * ig + in_group) * 4
    return model.conv_block(op)[k:k + 4]


def bias_vec4(model: FrozenModel, op, out_group: int) -> np.ndarray:
    g = model.graph
    taps = op.taps
    og, ig = g.tensor(op.output).groups, g.input_groups(op)
    return model.conv_block(op)[taps * og * ig * 4 + out_group]


def _size_uniform(level) -> str:
    return f"u_size_{level}"


# Compute passes run in 8×8 work groups; with ``block`` = b > 1 every invocation computes a
# b×b block of output pixels, so a work group covers 8b×8b pixels (pack.json's ``block``).
WEIGHTS = ("literal", "ubo")
# (most mat4s per pixel, block side): thin passes get the biggest blocks
BLOCK_RULES = ((36, 4), (144, 2))
BLOCKS = (1, 2, 4)
STORES = ("image", "buffer")
# How compute passes read tensors: "texture" (texelFetch and the bilinear filter) or "image"
# (the unfiltered reads as imageLoad from read-only image units, glsl/nn_images.glsl: llvmpipe's
# costs about half a texelFetch; the filter's reads stay samples; the same bits). Image units
# 0–7 are the outputs (store="image"), the read-only ones from IMAGE_BINDING_TENSORS.
READS = ("texture", "image")
IMAGE_BINDING_TENSORS = 8


def choose_block(p: Pass, target: str, weights: str) -> int:
    """Pixels per invocation side for pass ``p`` (:data:`BLOCK_RULES`).

    A compute 3×3 conv with literal weights that multiplies few mat4s per pixel (the thin
    full- and half-resolution convs) spends its time on texel fetches and image stores, not on
    multiply-adds: a b×b block reads one (b + 2)² patch per input group — 2.25 fetches per
    pixel for b = 4 instead of 9 — and llvmpipe runs the fewer, longer invocations faster
    (measured at 512²: blocks 4/2 by these rules ~20% faster than 2×2 blocks everywhere,
    ~40% faster than none). Wide deep convs keep one pixel per invocation: their code grows
    with b² and their pixels are few."""
    if target != "compute" or weights != "literal" or p.conv is None \
            or p.conv.kind != "conv3x3":
        return 1
    n_in = len(p.in_groups) if p.in_groups is not None else sum(s.groups for s in p.sources)
    m = 9 * n_in * len(p.out_groups)
    for most, b in BLOCK_RULES:
        if m <= most:
            return b
    return 1


def _lit(v) -> str:
    """A float32 as a GLSL literal that parses back to the same float32."""
    f = np.float32(v)
    if not np.isfinite(f):
        raise ValueError(f"non-finite weight {f} cannot be a GLSL literal")
    return np.format_float_scientific(f, unique=True, trim="-") if f != 0 else "0.0"


def _vec4(row) -> str:
    return f"vec4({', '.join(_lit(v) for v in row)})"


# The lower pooled cell (for even p, for odd p) of tap d's 2×2 along an axis, among the cells
# (p >> 1) − 1 … + 1 read as c{gi}_{row}_{col}: tap −1 → cell 0, tap +1 → cell 1, the centre
# tap → 0 or 1 by p's parity.
_UP_POOL_LOWER = {-1: (0, 0), 0: (0, 1), 1: (1, 1)}


def _up_pool_corner(gi: int, dx: int, dy: int, ox: int, oy: int) -> str:
    """GLSL for corner (ox, oy) of tap (dx, dy)'s 2×2 pooled cells (a select on ``podd``
    where the cell depends on the pixel's parity)."""
    (xe, xo), (ye, yo) = _UP_POOL_LOWER[dx], _UP_POOL_LOWER[dy]

    def row(y):
        a, b = f"c{gi}_{y}_{xe + ox}", f"c{gi}_{y}_{xo + ox}"
        return a if a == b else f"(podd.x ? {b} : {a})"
    r0, r1 = row(ye + oy), row(yo + oy)
    return r0 if r0 == r1 else f"(podd.y ? {r1} : {r0})"


class _Emitter:
    """What one pass's generated code declares and refers to, in the order it does: the
    declaration lines, the samplers (texture units), the size uniforms and — with
    ``weights="ubo"`` — the mat4s and bias vec4s of its uniform block. :meth:`mac` is the one
    place a weight becomes code."""

    def __init__(self, p: Pass, model: FrozenModel, weights: str, image_format: str = ""):
        self.p, self.model, self.weights = p, model, weights
        self.image_format = image_format  # the tensors' image format with reads="image"
        self.decl: list = []
        self.samplers: list = []          # [[uniform, texture]]
        self.images: list = []            # [[uniform, texture, binding]]
        self.sizes = {"u_out_size": p.level if not p.crop else "image"}
        self.mat4s: list = []
        self.biases: list = []
        self._ops = {op.output: op for op in model.graph.ops}
        self._terms: dict = {}            # mat4 key -> [(lanes, weight literal, component)]

    def size(self, level) -> str:
        """The size uniform of ``level`` (declared once, with the others, at the top)."""
        u = _size_uniform(level)
        self.sizes[u] = level
        return u

    def tensor_sampler(self, tensor: str, group: int) -> str:
        tex = f"t_{tensor}_{group}"
        entry = [tex, tensor_texture(tensor, group)]
        if entry not in self.samplers:
            self.samplers.append(entry)
            self.decl.append(f"uniform sampler2D {tex};")
        return tex

    def tensor_image(self, tensor: str, group: int) -> str:
        """The read-only image uniform of a tensor group (``reads="image"``), declared once at
        the next binding from :data:`IMAGE_BINDING_TENSORS`."""
        img = f"i_{tensor}_{group}"
        if all(u != img for u, _, _ in self.images):
            binding = IMAGE_BINDING_TENSORS + len(self.images)
            self.images.append([img, tensor_texture(tensor, group), binding])
            self.decl.append(f"layout({self.image_format}, binding = {binding}) readonly "
                             f"uniform image2D {img};")
        return img

    def mac(self, acc: str, x: str, key: tuple, indent: str) -> list:
        """``acc += W · x`` for the mat4 ``key`` = (op output, tap, out group, in group)."""
        if self.weights == "ubo":
            self.mat4s.append(key)
            return [f"{indent}{acc} += W[{len(self.mat4s) - 1}] * {x};"]
        if key not in self._terms:      # a block's pixels share their weights
            self._terms[key] = _literal_terms(weight_mat4(self.model, self._ops[key[0]],
                                                          *key[1:]))
        return [f"{indent}{acc}{lanes} += {w} * {x}.{comp};"
                for lanes, w, comp in self._terms[key]]

    def mac_matrix(self, acc: str, x: str, mat: np.ndarray, indent: str) -> list:
        """``acc += M · x`` for a literal mat4 given by its columns (Winograd's transformed
        weights)."""
        return [f"{indent}{acc}{lanes} += {w} * {x}.{comp};"
                for lanes, w, comp in _literal_terms(mat)]

    def bias(self, key: tuple) -> str:
        """The bias vec4 of (op output, out group): a literal, or the block's ``B[k]``."""
        if self.weights == "ubo":
            self.biases.append(key)
            return f"B[{len(self.biases) - 1}]"
        return _vec4(bias_vec4(self.model, self._ops[key[0]], key[1]))


def _literal_terms(mat) -> list:
    """A mat4 (its 4 columns: one vec4 of outputs per input lane) as literal multiply-add
    terms ``[(output lanes, weight literal, input lane)]``; zero rows — padding lanes — left
    out."""
    terms = []
    for i, c in enumerate(mat):
        rows = [r for r in range(4) if c[r] != 0]    # padding lanes are exact zeros
        if len(rows) == 4:
            terms.append(("", _vec4(c), "xyzw"[i]))
        elif rows:
            vals = ", ".join(_lit(c[r]) for r in rows)
            w = vals if len(rows) == 1 else f"vec{len(rows)}({vals})"
            terms.append(("." + "".join("xyzw"[r] for r in rows), w, "xyzw"[i]))
    return terms


# ---------------------------------------------------------------- fetch: the pass's inputs
def _fetchers(e: _Emitter, lerp: bool = False) -> tuple:
    """One fetch function per used input group: ``[(group, function)]``; the groups read
    as upsampled pooled tensors ``{group: (sampler, size uniform, pooled size uniform)}``;
    where the pass reads both the network input and the prior, ``(input group, prior group,
    function)`` of one function that fetches both with one depth read (else None); and, with
    ``lerp``, the groups read bilinearly upsampled ``{group: (sampler, size uniform, coarse
    size uniform)}`` (else empty)."""
    p = e.p
    fetchers, up_pool, host, up = [], {}, {}, {}
    # reads="image" loads the unfiltered reads; the texture filter's reads (pooling, pooled
    # cells, upsampling but by lerp) stay samples — four loads were ~2× slower than one
    # filtered sample in a wide pass — and so does every read of a tensor group the pass
    # also filters: llvmpipe ran a pass that both sampled a texture and loaded it as an
    # image ~2× slower
    filtered = {(s.tensor, k) for s in p.sources for k in range(s.groups)
                if s.kind in ("pool", "up_pool") or (s.kind == "upsample" and not lerp)}
    gi = 0
    for s in p.sources:
        for k in range(s.groups):
            if p.in_groups is None or gi in p.in_groups:
                size_u = e.size(s.level)
                as_image = e.image_format and s.kind in ("direct", "upsample") \
                    and (s.tensor, k) not in filtered
                if s.kind == "input":
                    body_f = f"return fetch_input(q, {size_u});"
                    host["input"] = (gi, size_u)
                elif s.kind == "prior":
                    body_f = f"return fetch_prior(q, {size_u});"
                    host["prior"] = (gi, size_u)
                elif as_image:
                    img = e.tensor_image(s.tensor, k)
                    if s.kind == "direct":
                        body_f = f"return LOAD_DIRECT({img}, q, {size_u});"
                    else:   # the lerp kernel reads its coarse cells (_coarse_cell) instead
                        src_u = e.size(s.level + 1)
                        body_f = (f"if (outside(q, {size_u})) return vec4(0.0); ivec2 i0, i1; "
                                  f"vec2 l0, l1; up_taps(q, {src_u}, i0, i1, l0, l1); "
                                  f"return up_blend(l0, l1, imageLoad({img}, i0), "
                                  f"imageLoad({img}, ivec2(i1.x, i0.y)), "
                                  f"imageLoad({img}, ivec2(i0.x, i1.y)), imageLoad({img}, i1));")
                        up[gi] = (img, size_u, src_u)
                else:
                    tex = e.tensor_sampler(s.tensor, k)
                    if s.kind == "up_pool":
                        src_u = e.size(s.level + 1)
                        body_f = f"return fetch_up_pool({tex}, q, {size_u}, {src_u});"
                        up_pool[gi] = (tex, size_u, src_u)
                    else:
                        fn = "fetch_direct" if s.kind == "direct" else "fetch_filtered"
                        body_f = f"return {fn}({tex}, q, {size_u});"
                        if s.kind == "upsample" and lerp:
                            up[gi] = (tex, size_u, e.size(s.level + 1))
                e.decl.append(f"vec4 f{gi}(ivec2 q) {{ {body_f} }}")
                fetchers.append((gi, f"f{gi}"))
            gi += 1
    both = None
    if len(host) == 2 and host["input"][1] == host["prior"][1]:
        (a, size_u), (b, _) = host["input"], host["prior"]
        both = (a, b, f"f{a}_{b}")
        e.decl.append(f"void f{a}_{b}(ivec2 q, out vec4 x, out vec4 pr) "
                      f"{{ fetch_input_prior(q, {size_u}, x, pr); }}")
    return fetchers, up_pool, both, up


def _head_fetches(e: _Emitter) -> list:
    """The fused head's extra sources (the prior), read at the pixel itself."""
    exprs = []
    for s in e.p.head_extra or []:
        if s.kind != "prior":
            raise ValueError(f"pass {e.p.name}: a fused head reads only a prior besides its "
                             "pass")
        exprs.append(f"fetch_prior(p, {e.size(s.level)})")
    return exprs


def _block_patch(fetchers: list, block: int, halo: int, both=None, skip=()) -> list:
    """Compute, block > 1: the block's input patch, read once for all its pixels (``both``,
    from :func:`_fetchers`: the input and prior groups' texels by one call each; the groups in
    ``skip`` are read otherwise: the lerp kernel's coarse cells)."""
    lines = [f"    ivec2 p0 = p * {block};", "    if (outside(p0, u_out_size)) return;"]
    side = block + 2 * halo
    if both is not None:
        a, b, fname = both
        for r in range(side):
            for c in range(side):
                lines.append(f"    vec4 x{a}_{r}_{c}, x{b}_{r}_{c}; {fname}(p0 + "
                             f"ivec2({c - halo}, {r - halo}), x{a}_{r}_{c}, x{b}_{r}_{c});")
    for gi, fname in fetchers:
        if (both is not None and gi in both[:2]) or gi in skip:
            continue
        for r in range(side):
            for c in range(side):
                lines.append(f"    vec4 x{gi}_{r}_{c} = {fname}(p0 + ivec2({c - halo}, "
                             f"{r - halo}));")
    return lines


TILE = 10       # a work group's shared input tile side: its 8×8 pixels and a 1-pixel halo


def _tile_prologue(e: _Emitter, fetchers: list) -> list:
    """Compute, ``tile``: the work group loads its (8 + 2)² input texels of every group into
    shared memory once (one fetch per texel instead of nine), then waits for all of them."""
    for gi, _ in fetchers:
        e.decl.append(f"shared vec4 s{gi}[{TILE * TILE}];")
    lines = ["    ivec2 l = ivec2(gl_LocalInvocationID.xy);",
             "    ivec2 t0 = ivec2(gl_WorkGroupID.xy) * 8 - ivec2(1);",
             f"    for (int i = int(gl_LocalInvocationIndex); i < {TILE * TILE}; i += 64) {{",
             f"        ivec2 q = t0 + ivec2(i % {TILE}, i / {TILE});"]
    lines += [f"        s{gi}[i] = {fname}(q);" for gi, fname in fetchers]
    lines += ["    }", "    barrier();    // every invocation reaches it: the bounds check follows",
              "    if (outside(p, u_out_size)) return;"]
    return lines


def _coarse_cell(gi: int, tex: str, base: str, i: int, j: int, src_u: str, pooled: bool) -> str:
    """The line reading cell ``c{gi}_{j}_{i}``: coarse texel ``base`` + (i − 1, j − 1),
    edge-clamped to the coarse size ``src_u`` (PyTorch's border rule) — a filtered pooling
    sample of the finer tensor where ``pooled``, else the texel itself."""
    q = f"clamp({base} + ivec2({i - 1}, {j - 1}), ivec2(0), {src_u} - ivec2(1))"
    read = f"sample_at({tex}, {q}, {src_u})" if pooled else _texel(tex, q)
    return f"    vec4 c{gi}_{j}_{i} = {read};"


def _is_image(uniform: str) -> bool:
    """A tensor group's uniform is an image (:meth:`_Emitter.tensor_image`), not a sampler."""
    return uniform.startswith("i_")


def _texel(uniform: str, q: str) -> str:
    """The unfiltered read of texel ``q`` of a tensor group's sampler or image."""
    return f"imageLoad({uniform}, {q})" if _is_image(uniform) else f"texelFetch({uniform}, {q}, 0)"


def _shared_up_pool_cells(up_pool: dict, upsampled: dict | None = None) -> tuple:
    """Upsampled pooled groups in unblocked literal passes: the 3×3 taps of pixel p read only
    the 3×3 pooled cells (p >> 1) − 1 … + 1, so those are sampled once (9 filtered reads
    instead of 36) and each tap picks its 2×2 of them by p's parity; the interpolation is
    fetch_up_pool's, so the result has the same bits. The ``upsampled`` groups (the lerp
    kernel's bilinearly upsampled tensors) are read the same way from their own coarse texels
    (unfiltered fetches). Returns the prologue lines and ``{group: tap (dx, dy) ->
    expression}``."""
    prologue = ["    ivec2 pm = p >> 1;", "    bvec2 podd = equal(p & ivec2(1), ivec2(1));"]
    taps = {}
    cells = [(g, v, True) for g, v in up_pool.items()] + \
        [(g, v, False) for g, v in (upsampled or {}).items()]
    for gi, (tex, size_u, src_u), pooled in cells:
        prologue += [_coarse_cell(gi, tex, "pm", i, j, src_u, pooled)
                     for j in range(3) for i in range(3)]

        def tap_expr(dx, dy, gi=gi, size_u=size_u, src_u=src_u):
            corners = ", ".join(_up_pool_corner(gi, dx, dy, ox, oy)
                                for ox, oy in ((0, 0), (1, 0), (0, 1), (1, 1)))
            return f"up_pool_tap(p + ivec2({dx}, {dy}), {size_u}, {src_u}, {corners})"
        taps[gi] = tap_expr
    return prologue, taps


# Winograd F(2×2, 3×3) (Lavin & Gray 2016): a 2×2 output block of a 3×3 conv from its 4×4
# input patch d as Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A — 16 mat4 products per (out, in) group pair
# instead of the direct block's 36
WINO_BT = np.array([[1, 0, -1, 0], [0, 1, 1, 0], [0, -1, 1, 0], [0, 1, 0, -1]], np.float64)
WINO_G = np.array([[1, 0, 0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0, 0, 1]], np.float64)
WINO_AT = np.array([[1, 1, 1, 0], [0, 1, -1, -1]], np.float64)


def winograd_mat4(model: FrozenModel, op, i: int, j: int, out_group: int,
                  in_group: int) -> np.ndarray:
    """Entry (i, j) of G g Gᵀ for one packed (out group, in group) weight block, as a mat4's
    columns (float32): g[a][b] is the weight of tap (dx, dy) = (b − 1, a − 1)."""
    acc = np.zeros((4, 4))
    for a in range(3):
        for b in range(3):
            c = WINO_G[i, a] * WINO_G[j, b]
            if c:
                acc += c * weight_mat4(model, op, a * 3 + b, out_group, in_group)
    return acc.astype(np.float32)


def _signed_sum(terms) -> str:
    """``a + b - c`` of (coefficient ±1, expression) pairs (zero coefficients left out)."""
    out = ""
    for c, x in terms:
        if c == 0:
            continue
        sign = "-" if c < 0 else ("+" if out else "")
        out += f" {sign} {x}" if out else f"{sign}{x}"
    return out.strip() or "vec4(0.0)"


def _winograd_transforms(e: _Emitter, fetchers) -> list:
    """Compute, ``kernel="winograd"``: after the block's 4×4 patch (:func:`_block_patch`, block
    2), the input transform Bᵀ d B of every input group and the 16 products
    ``m{o}_{i}_{j}`` of every output group."""
    p, lines = e.p, []
    op = e._ops[p.conv.output]
    for gi, _ in fetchers:
        for i in range(4):
            for c in range(4):
                lines.append(f"    vec4 w{gi}_{i}_{c} = " + _signed_sum(
                    (WINO_BT[i, r], f"x{gi}_{r}_{c}") for r in range(4)) + ";")
        for i in range(4):
            for j in range(4):
                lines.append(f"    vec4 v{gi}_{i}_{j} = " + _signed_sum(
                    (WINO_BT[j, c], f"w{gi}_{i}_{c}") for c in range(4)) + ";")
    for o in p.out_groups:
        for i in range(4):
            for j in range(4):
                m = f"m{o}_{i}_{j}"
                lines.append(f"    vec4 {m} = vec4(0.0);")
                for gi, _ in fetchers:
                    lines.extend(e.mac_matrix(m, f"v{gi}_{i}_{j}",
                                              winograd_mat4(e.model, op, i, j, o, gi), "    "))
    return lines


def _winograd_pixel(e: _Emitter, partial_tex, bx: int, by: int, ind: str) -> list:
    """``acc{o}`` of block pixel (bx, by): bias, partial sum and Aᵀ m A's entry."""
    p, b = e.p, []
    for o in p.out_groups:
        init = e.bias((p.conv.output, o)) if p.bias else "vec4(0.0)"
        y = _signed_sum((WINO_AT[by, i] * WINO_AT[bx, j], f"m{o}_{i}_{j}")
                        for i in range(4) for j in range(4))
        b.append(f"{ind}vec4 acc{o} = {init} + ({y});")
        if p.partial_in:
            b.append(f"{ind}acc{o} += {_texel(partial_tex[o], 'p')};")
    return b


# kernel="lerp": a conv over a bilinearly ×2 upsampled tensor reads that tensor's coarse cells
# unfiltered (texelFetch at edge-clamped coordinates: PyTorch's border rule) and interpolates
# them in the shader with the constant weights of align_corners=False: fine position q = 2i
# is 0.25·c[i − 1] + 0.75·c[i], q = 2i + 1 is 0.75·c[i] + 0.25·c[i + 1]. In a block (even side
# b, first pixel p0 even) each patch position's parity, so its weights, is known here:
# patch column k (q = p0 − 1 + k) blends cells (k >> 1, (k >> 1) + 1) of the cells
# m0 − 1 … m0 + b/2 (m0 = p0 / 2) with (0.75, 0.25) for even k, ((k − 1) / 2, (k + 1) / 2)
# with (0.25, 0.75) for odd k.
def _lerp_axis(k: int) -> tuple:
    """(lower cell, upper cell, their weights) of patch column / row ``k``."""
    return (k >> 1, (k >> 1) + 1, 0.75, 0.25) if k % 2 == 0 else \
        ((k - 1) >> 1, (k + 1) >> 1, 0.25, 0.75)


def _lerp_patch(up: dict, block: int, halo: int) -> list:
    """Compute, ``kernel="lerp"``, block > 1: every upsampled group's block patch
    ``x{gi}_{row}_{col}`` (as :func:`_block_patch` names it) from its coarse cells: the cells
    read once, each row of them interpolated along x, then along y; 0 outside the consumer's
    input (the conv's zero padding)."""
    lines = ["    ivec2 m0 = p0 >> 1;"]
    side, cside = block + 2 * halo, block // 2 + 2
    for gi, (tex, size_u, src_u) in up.items():
        lines += [_coarse_cell(gi, tex, "m0", i, j, src_u, False)
                  for j in range(cside) for i in range(cside)]
        for j in range(cside):
            for k in range(side):
                a, b, wa, wb = _lerp_axis(k)
                lines.append(f"    vec4 h{gi}_{j}_{k} = {wa} * c{gi}_{j}_{a} + {wb} * "
                             f"c{gi}_{j}_{b};")
        for r in range(side):
            a, b, wa, wb = _lerp_axis(r)
            for k in range(side):
                lines.append(f"    vec4 x{gi}_{r}_{k} = outside(p0 + ivec2({k - halo}, "
                             f"{r - halo}), {size_u}) ? vec4(0.0) : {wa} * h{gi}_{a}_{k} + "
                             f"{wb} * h{gi}_{b}_{k};")
    return lines


# ------------------------------------------------------------------ conv: one output pixel
def _accumulate(e: _Emitter, fetchers, taps, partial_tex, shared, block, halo, bx, by, ind,
                tile=False):
    """``acc{o}`` for every output group: bias, partial sum, then every tap's mat4s (or, for
    a copy pass, the fetched input); ``tile``: the taps read the work group's shared tile."""
    p, outs, b = e.p, e.p.out_groups, []
    if p.conv is None:
        if len(fetchers) != len(outs):
            raise ValueError(f"pass {p.name}: copy pass with {len(fetchers)} inputs, "
                             f"{len(outs)} outputs")
        return [f"{ind}vec4 acc{o} = {fname}(p);" for (gi, fname), o in zip(fetchers, outs)]
    for o in outs:
        init = e.bias((p.conv.output, o)) if p.bias else "vec4(0.0)"
        b.append(f"{ind}vec4 acc{o} = {init};")
        if p.partial_in:
            b.append(f"{ind}acc{o} += {_texel(partial_tex[o], 'p')};")
    if e.weights == "ubo" and len(taps) == 9:
        # a loop over the 9 taps keeps the shader small; weights are indexed as
        # t * stride + constant
        stride = len(fetchers) * len(outs)
        b.append(f"{ind}for (int t = 0; t < 9; ++t) {{")
        b.append(f"{ind}    ivec2 q = p + ivec2(t - 3 * (t / 3) - 1, t / 3 - 1);")
        k = 0
        for gi, fname in fetchers:
            b.append(f"{ind}    x = {fname}(q);")
            for o in outs:
                b.append(f"{ind}    acc{o} += W[t * {stride} + {k}] * x;")
                k += 1
        b.append(f"{ind}}}")
        e.mat4s.extend((p.conv.output, t, o, gi) for t in range(9) for gi, _ in fetchers
                       for o in outs)
        return b
    for t, (dx, dy) in enumerate(taps):
        for gi, fname in fetchers:
            if tile:
                b.append(f"{ind}x = s{gi}[(l.y + {dy + 1}) * {TILE} + l.x + {dx + 1}];")
                x = "x"
            elif block == 1 and gi in shared:
                b.append(f"{ind}x = {shared[gi](dx, dy)};")
                x = "x"
            elif block == 1:
                b.append(f"{ind}x = {fname}(p + ivec2({dx}, {dy}));")
                x = "x"
            else:
                x = f"x{gi}_{by + dy + halo}_{bx + dx + halo}"
            for o in outs:
                b.extend(e.mac(f"acc{o}", x, (p.conv.output, t, o, gi), ind))
    return b


def _finish(e: _Emitter, head_fetch: list, ind: str) -> tuple:
    """Activation, fused head, squash and background mask: (lines, result expression or None
    — None when the pass stores its ``acc{o}``)."""
    p, outs, b = e.p, e.p.out_groups, []
    if p.act is not None:
        for o in outs:
            b.append(f"{ind}acc{o} = mix({float(p.act)!r} * acc{o}, acc{o}, "
                     f"vec4(greaterThanEqual(acc{o}, vec4(0.0))));")
    result = None
    if p.head is not None:
        b.append(f"{ind}vec4 h = {e.bias((p.head.output, 0))};")
        for o in outs:
            b.extend(e.mac("h", f"acc{o}", (p.head.output, 0, 0, o), ind))
        for k, expr in enumerate(head_fetch):
            b.append(f"{ind}vec4 xh{k} = {expr};")
            b.extend(e.mac("h", f"xh{k}", (p.head.output, 0, 0, len(outs) + k), ind))
        result = "h.x"
        if p.squash == "sigmoid":
            b.append(f"{ind}float ao = 1.0 / (1.0 + exp(-h.x));")
            result = "ao"
        elif p.squash == "clamp01":
            b.append(f"{ind}float ao = clamp(h.x, 0.0, 1.0);")
            result = "ao"
    elif p.squash == "sigmoid":
        for o in outs:
            b.append(f"{ind}acc{o} = vec4(1.0) / (vec4(1.0) + exp(-acc{o}));")
    elif p.squash == "clamp01":
        for o in outs:
            b.append(f"{ind}acc{o} = clamp(acc{o}, 0.0, 1.0);")
    if p.mask:
        v = result or f"acc{outs[0]}.x"
        b.append(f"{ind}float ao_out = valid_depth(p) ? {v} : 1.0;")
        result = "ao_out"
    return b, result


# ------------------------------------------------------------------- store: the outputs
def _store(p: Pass, target: str, store: str, fp16: bool, result, ind: str) -> list:
    """Write the pixel's AO (the final pass) or its ``acc{o}`` to the outputs."""
    if p.output == "ao":
        if target == "fragment":
            return [f"{ind}o_0 = vec4({result}, 0.0, 0.0, 1.0);"]
        if store == "buffer":
            # the result goes to the host's layout (u_flip_y), like the inputs came from it
            return [f"{ind}{{ ivec2 hq = host_texel(p); "
                    f"o_0[hq.y * u_out_size.x + hq.x] = {result}; }}"]
        return [f"{ind}imageStore(o_0, host_texel(p), vec4({result}, 0.0, 0.0, 1.0));"]
    b = []
    for k, o in enumerate(p.out_groups):
        v = f"fp16_saturate(acc{o})" if fp16 else f"acc{o}"
        if target == "fragment":
            b.append(f"{ind}o_{k} = {v};")
        elif store == "buffer" and fp16:
            b.append(f"{ind}{{ vec4 v = {v}; o_{k}[p.y * u_out_size.x + p.x] = "
                     "uvec2(packHalf2x16(v.xy), packHalf2x16(v.zw)); }")
        elif store == "buffer":
            b.append(f"{ind}o_{k}[p.y * u_out_size.x + p.x] = {v};")
        else:
            b.append(f"{ind}imageStore(o_{k}, p, {v});")
    return b


def _output_decls(p: Pass, target: str, store: str, fp16: bool) -> list:
    def out_decl(k, image_fmt, elem):
        if target == "fragment":
            return f"out vec4 o_{k};"
        if store == "buffer":
            return f"layout(std430, binding = {k}) writeonly buffer Out{k} {{ {elem} o_{k}[]; }};"
        return f"layout({image_fmt}, binding = {k}) writeonly uniform image2D o_{k};"

    if p.output == "ao":
        return [out_decl(0, "r32f", "float")]
    fmt = "rgba16f" if fp16 else "rgba32f"
    return [out_decl(k, fmt, "uvec2" if fp16 else "vec4") for k in range(len(p.out_groups))]


KERNELS = ("direct", "tile", "winograd", "lerp")


def pick_kernel(kernel: str, target: str | None = None, weights: str | None = None) -> str:
    """``"auto"`` → the default kernel: lerp where it runs (compute target, literal weights;
    ``None``: not known yet), else direct. Lerp is the direct kernel with its upsampled inputs
    interpolated in the shader from unfiltered coarse texels: on llvmpipe (one thread,
    interleaved) its half-resolution up pass was 24–29 % faster in every run and the other
    passes level, the whole network between 11 % faster and 13 % slower over the runs in the
    README's speed section. (Two quiet ``deepao bench inference`` runs disagreed on
    Winograd: −11 % in one, +32 % at 512² and +12 % at 1080p in the next; so Winograd stays an
    option, not the default.) Any other value as given."""
    if kernel != "auto":
        return kernel
    return "lerp" if target in (None, "compute") and weights in (None, "literal") else "direct"


def check_kernel(kernel: str, target: str | None = None, weights: str | None = None,
                 arg: str = "kernel") -> str:
    """The one check of a 3×3 conv kernel choice: ``kernel`` resolved (:func:`pick_kernel`),
    or :class:`InputError` naming ``arg`` when it is not ``"auto"`` or one of :data:`KERNELS`,
    or when ``target``/``weights`` (each checked where given) cannot run it: tile, winograd and
    lerp need the compute target and literal weights (tile: shared memory; winograd: a 2×2
    block's literal products; lerp: the direct kernel's literal taps)."""
    what = f"{arg} {kernel}" if arg.startswith("--") else f"{arg}={kernel!r}"
    if kernel not in ("auto",) + KERNELS:
        raise InputError(f"{what}: expected 'auto' or one of {', '.join(KERNELS)}")
    kernel = pick_kernel(kernel, target, weights)
    if kernel != "direct" and ((target is not None and target != "compute")
                               or (weights is not None and weights != "literal")):
        raise InputError(f"{what} needs the compute target and literal weights "
                         "(tile: shared memory; winograd: a 2×2 block's literal products; "
                         "lerp: the direct kernel's literal weights)")
    return kernel


def check_reads(reads: str, target: str | None = None, arg: str = "reads",
                needs: str = "the compute target", auto: bool = False) -> str:
    """The one check of a ``reads`` choice (:data:`READS`, and ``"auto"`` where ``auto``):
    ``reads``, or :class:`InputError` naming ``arg`` when it is not one of them, or when it is
    ``"image"`` and ``target`` (checked where given) is not compute (``needs`` says what it
    needs)."""
    what = f"{arg} {reads}" if arg.startswith("--") else f"{arg}={reads!r}"
    allowed = (("auto",) if auto else ()) + READS
    if reads not in allowed:
        raise InputError(f"{what}: expected one of {', '.join(allowed)}")
    if reads == "image" and target is not None and target != "compute":
        raise InputError(f"{what} needs {needs}")
    return reads


def _check(p: Pass, target: str, weights: str, block, store: str,
           kernel: str = "direct", reads: str = "texture") -> int:
    if target not in ("compute", "fragment"):
        raise ValueError(f"unknown target {target!r}")
    check_reads(reads, target)
    if p.output == "ao" and not p.crop:
        raise ValueError(f"pass {p.name}: the AO output is written by a pass over the image size")
    if store not in STORES or (store == "buffer" and target != "compute"):
        raise ValueError(f"store={store!r}: expected one of {', '.join(STORES)} "
                         "('buffer' needs the compute target)")
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r}: expected one of {', '.join(WEIGHTS)}")
    if kernel == "auto":
        raise ValueError("kernel='auto': resolve it first (check_kernel)")
    check_kernel(kernel, target, weights)
    conv3 = p.conv is not None and p.conv.kind == "conv3x3"
    if kernel == "tile" and conv3 and block not in (None, 1):
        raise ValueError(f"block={block}: shared-memory tiles compute one pixel an invocation")
    if kernel == "winograd" and conv3 and block not in (None, 2):
        raise ValueError(f"block={block}: Winograd F(2×2, 3×3) computes a 2×2 block an "
                         "invocation")
    if block is None:
        block = {"tile": 1, "winograd": 2}.get(kernel, 0) if conv3 else 0
        block = block or choose_block(p, target, weights)
    if block not in BLOCKS or (block > 1 and (target != "compute" or weights != "literal")):
        raise ValueError(f"block={block}: expected one of {BLOCKS}; blocks > 1 need a compute "
                         "target and literal weights")
    return block


def generate(p: Pass, model: FrozenModel, target: str, fp16: bool = False,
             weights: str = "literal", block: int | None = None,
             store: str = "image", kernel: str = "direct", reads: str = "texture",
             host_images: bool = False) -> Pass:
    """GLSL for pass ``p``: a copy of ``p`` with the program's fields filled (``shaders``,
    ``samplers``, ``sizes``, ``has_input``, ``block``, and ``mat4s``/``biases`` with
    ``weights="ubo"``).

    ``weights="literal"`` writes every weight into the code as a constant and unrolls the 9
    taps (llvmpipe runs this ~3× faster than indexing a uniform block: LLVM folds the
    constants into its multiply-adds); ``"ubo"`` indexes the pass's uniform block in a tap
    loop. ``block`` (default :func:`choose_block`) is the side of the pixel block one compute
    invocation computes: it reads the block's input patch once and then runs every pixel's
    body from it. ``store`` (compute): ``"image"`` writes each output texture with
    ``imageStore``; ``"buffer"`` writes output binding k to the shader storage buffer at
    binding k, row-major over the output's texture (``vec4`` per texel; ``float`` for the AO;
    with fp16 two ``packHalf2x16`` words) — the host then copies it into the texture
    (llvmpipe's ``imageStore`` costs ~20 ns a texel, more than the copy). ``kernel`` (compute,
    literal weights; variants for 3×3 convs, :data:`KERNELS`): ``"direct"`` as above;
    ``"tile"``: each 8×8 work group reads its input tile with a one-pixel halo into shared
    memory once, and the taps read it from there; ``"winograd"``: Winograd F(2×2, 3×3) on
    2×2 blocks (16 mat4 products per group pair instead of 36; the same AO within float
    rounding); ``"lerp"``: the direct kernel, but a bilinearly upsampled input is read as its
    coarse cells (unfiltered texel fetches, each once per pixel block) and interpolated in the
    shader (:func:`_lerp_patch`; one pixel an invocation: :func:`_shared_up_pool_cells`).
    ``reads`` (:data:`READS`): ``"texture"`` samples every input; ``"image"`` (compute) loads
    the unfiltered reads of tensors — read directly, the lerp kernel's coarse cells, partial
    sums — from read-only image units (``images``: [uniform, texture, binding]); the filter's
    reads (pooling, pooled cells, upsampling but by lerp) stay samples, and so does every read
    of a tensor group the pass also filters. The host textures are sampled, but with
    ``host_images`` (``reads="image"`` only) the host depth and prior are loaded from
    read-only R32F images too (``u_depth_image``, ``u_prior_image``, after the tensors'
    bindings; their textures ``input:depth``, ``input:prior`` in ``images``): the host must
    give them as R32F textures. The normals stay sampled (RGB formats are not image formats).

    The parts: :func:`_fetchers` (the inputs), :func:`_accumulate` (the conv of one pixel),
    :func:`_finish` (activation, head, mask), :func:`_store`, around one :class:`_Emitter`.
    """
    block = _check(p, target, weights, block, store, kernel, reads)
    if host_images and reads != "image":
        raise ValueError("host_images needs reads='image'")
    conv3 = target == "compute" and p.conv is not None and p.conv.kind == "conv3x3"
    tile, wino = conv3 and kernel == "tile", conv3 and kernel == "winograd"
    lerp_k = conv3 and kernel == "lerp"
    e = _Emitter(p, model, weights,
                 ("rgba16f" if fp16 else "rgba32f") if reads == "image" else "")
    extra = list(p.head_extra or [])
    has_prior = any(s.kind == "prior" for s in p.used_sources() + extra)
    has_input = any(s.kind == "input" for s in p.sources) or p.mask or has_prior
    fetchers, up_pool, both, lerp = _fetchers(e, lerp_k)
    head_fetch = _head_fetches(e)
    if has_input:
        e.samplers = [["u_depth", "input:depth"], ["u_normal", "input:normal"]] + e.samplers
    if has_prior:
        e.samplers.append(["u_prior", "input:prior"])
    for u in sorted(e.sizes):
        e.decl.insert(0, f"uniform ivec2 {u};")
    taps = [(0, 0)] if p.conv is None or p.conv.kind == "conv1x1" else \
        [(t % 3 - 1, t // 3 - 1) for t in range(9)]
    halo = -min(dy for _, dy in taps)     # patch cells left of / above a block's first pixel
    partial_read = e.tensor_image if reads == "image" else e.tensor_sampler
    partial_tex = {o: partial_read(p.partial_in, o) for o in p.out_groups} \
        if p.partial_in else {}
    shared_prologue, shared = [], {}
    if block == 1 and weights == "literal" and len(taps) == 9 and (up_pool or lerp) \
            and not tile:
        shared_prologue, shared = _shared_up_pool_cells(up_pool, lerp)

    def pixel(bx, by, ind):
        b = _winograd_pixel(e, partial_tex, bx, by, ind) if wino else \
            _accumulate(e, fetchers, taps, partial_tex, shared, block, halo, bx, by, ind, tile)
        tail, result = _finish(e, head_fetch, ind)
        return b + tail + _store(p, target, store, fp16, result, ind)

    body = []
    if tile:
        body.extend(_tile_prologue(e, fetchers))
    elif target == "compute" and block == 1:
        body.append("    if (outside(p, u_out_size)) return;")
    elif target == "compute":
        body.extend(_block_patch(fetchers, block, halo, both, skip=lerp))
        if lerp:
            body.extend(_lerp_patch(lerp, block, halo))
        if wino:
            body.extend(_winograd_transforms(e, fetchers))
    if block == 1:
        if p.conv is not None:
            body.append("    vec4 x;")
        if target == "fragment" and p.output == "ao":
            body.append("    p = host_texel(p);  // this fragment is a host-layout pixel")
        body.extend(shared_prologue)
        body.extend(pixel(0, 0, "    "))
    else:
        for by in range(block):
            for bx in range(block):
                body.append(f"    {{ ivec2 p = p0 + ivec2({bx}, {by});")
                body.append("    if (!outside(p, u_out_size)) {")
                body.extend(pixel(bx, by, "        "))
                body.append("    } }")
    if e.mat4s or e.biases:
        e.decl.append("layout(std140) uniform Weights {")
        if e.mat4s:
            e.decl.append(f"    mat4 W[{len(e.mat4s)}];")
        if e.biases:
            e.decl.append(f"    vec4 B[{len(e.biases)}];")
        e.decl.append("};")
    e.decl.extend(_output_decls(p, target, store, fp16))
    defines = {}
    if has_input:
        norm = model.graph.norm
        defines.update(HAS_INPUT=True, DEPTH_CLAMP=float(norm["depth_clamp"]),
                       DEPTH_SCALE=float(norm["depth_scale"]))
        if norm.get("depth_encoding", "linear") == "log":
            defines["DEPTH_LOG"] = True
    if has_prior:
        defines["HAS_PRIOR"] = True
    if host_images and has_input:   # declared in nn_common.glsl, at the next bindings
        for define, uniform, tex in (("HOST_DEPTH_IMAGE", "u_depth", "input:depth"),
                                     ("HOST_PRIOR_IMAGE", "u_prior", "input:prior")):
            if [uniform, tex] in e.samplers:
                binding = IMAGE_BINDING_TENSORS + len(e.images)
                defines[define] = binding
                e.samplers.remove([uniform, tex])
                e.images.append([uniform + "_image", tex, binding])
    if e.images:
        e.decl.insert(0, '#include "nn_images.glsl"')
    template = "nn_compute.glsl" if target == "compute" else "nn_fragment.glsl"
    text = shader_source.glsl_dir().joinpath(template).read_text()
    text = text.replace("//@generated declarations", "\n".join(e.decl))
    text = text.replace("//@generated body", "\n".join(body))
    stages = {"compute": "COMPUTE_SHADER"} if target == "compute" else \
        {"vertex": "VERTEX_SHADER", "fragment": "FRAGMENT_SHADER"}
    shaders = {stage: shader_source.load_source(template, kind, defines, text=text).text
               for stage, kind in stages.items()}
    return dataclasses.replace(p, shaders=shaders, samplers=e.samplers, images=e.images,
                               sizes=dict(e.sizes),
                               has_input=has_input, block=block,
                               mat4s=e.mat4s if weights == "ubo" else [],
                               biases=e.biases if weights == "ubo" else [])
