"""Renders a planned :class:`~deepao.engine.inference.plan.Pass` into GLSL source.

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

from dataclasses import dataclass, field

import numpy as np

from deepao.engine import shader_source
from deepao.engine.format import FrozenModel

from .plan import Pass

@dataclass
class PassProgram:
    """Everything the runtime needs to run one pass."""
    name: str
    target: str
    source: object                   # shader_source.Source (compute) or (vs, fs) pair
    samplers: list                   # [(uniform, tensor, group)]; tensor "" = depth/normal
    outputs: list                    # [(tensor, group)] in output binding order
    mat4s: list                      # [(op_output, tap, out_group, in_group)] in W order
    biases: list                     # [(op_output, out_group)] in B order
    levels: dict                     # uniform name -> level (or "image")
    dispatch_level: int
    crop: bool
    has_input: bool
    block: int = 1                   # output pixels per invocation side (compute)
    defines: dict = field(default_factory=dict)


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


def generate(p: Pass, model: FrozenModel, target: str, fp16: bool = False,
             weights: str = "literal", block: int | None = None,
             store: str = "image") -> PassProgram:
    """GLSL for pass ``p``.

    ``weights="literal"`` writes every weight into the code as a constant and unrolls the 9
    taps (llvmpipe runs this ~3× faster than indexing a uniform block: LLVM folds the
    constants into its multiply-adds); ``"ubo"`` indexes the pass's uniform block in a tap
    loop. ``block`` (default :func:`choose_block`) is the side of the pixel block one compute
    invocation computes: it reads the block's input patch once and then runs every pixel's
    body from it. ``store`` (compute): ``"image"`` writes each output texture with
    ``imageStore``; ``"buffer"`` writes output binding k to the shader storage buffer at
    binding k, row-major over the output's texture (``vec4`` per texel; ``float`` for the AO;
    with fp16 two ``packHalf2x16`` words) — the host then copies it into the texture
    (llvmpipe's ``imageStore`` costs ~20 ns a texel, more than the copy).
    """
    if target not in ("compute", "fragment"):
        raise ValueError(f"unknown target {target!r}")
    if p.output == "ao" and not p.crop:
        raise ValueError(f"pass {p.name}: the AO output is written by a pass over the image size")
    if store not in STORES or (store == "buffer" and target != "compute"):
        raise ValueError(f"store={store!r}: expected one of {', '.join(STORES)} "
                         "('buffer' needs the compute target)")
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r}: expected one of {', '.join(WEIGHTS)}")
    if block is None:
        block = choose_block(p, target, weights)
    if block not in BLOCKS or (block > 1 and (target != "compute" or weights != "literal")):
        raise ValueError(f"block={block}: expected one of {BLOCKS}; blocks > 1 need a compute "
                         "target and literal weights")
    decl, body = [], []
    samplers, outputs, mat4s, biases = [], [], [], []
    ops = {op.output: op for op in model.graph.ops}

    literal_terms = {}      # mat4 key -> [(lanes written, weight literal, input component)]

    def mac(acc, x, key, indent):
        """``acc += W · x`` for the mat4 ``key`` = (op output, tap, out group, in group)."""
        if weights == "ubo":
            mat4s.append(key)
            return [f"{indent}{acc} += W[{len(mat4s) - 1}] * {x};"]
        if key not in literal_terms:    # a block's pixels share their weights
            terms = []
            for i, c in enumerate(weight_mat4(model, ops[key[0]], *key[1:])):
                rows = [r for r in range(4) if c[r] != 0]    # padding lanes are exact zeros
                if len(rows) == 4:
                    terms.append(("", _vec4(c), "xyzw"[i]))
                elif rows:
                    vals = ", ".join(_lit(c[r]) for r in rows)
                    w = vals if len(rows) == 1 else f"vec{len(rows)}({vals})"
                    terms.append(("." + "".join("xyzw"[r] for r in rows), w, "xyzw"[i]))
            literal_terms[key] = terms
        return [f"{indent}{acc}{lanes} += {w} * {x}.{comp};"
                for lanes, w, comp in literal_terms[key]]

    def bias(key):
        if weights == "ubo":
            biases.append(key)
            return f"B[{len(biases) - 1}]"
        return _vec4(bias_vec4(model, ops[key[0]], key[1]))

    levels = {"u_out_size": p.level if not p.crop else "image"}
    extra = list(p.head_extra or [])
    has_prior = any(s.kind == "prior" for s in p.used_sources() + extra)
    has_input = any(s.kind == "input" for s in p.sources) or p.mask or has_prior
    # ---- sources: one fetch function per used input group
    fetchers = []   # (global input group index, function name)
    up_pool = {}    # group index -> (sampler, size uniform, pooled size uniform)
    gi = 0
    for s in p.sources:
        for k in range(s.groups):
            use = p.in_groups is None or gi in p.in_groups
            if use:
                fname = f"f{gi}"
                size_u = _size_uniform(s.level)
                levels[size_u] = s.level
                if s.kind == "input":
                    body_f = f"return fetch_input(q, {size_u});"
                elif s.kind == "prior":
                    body_f = f"return fetch_prior(q, {size_u});"
                else:
                    tex = f"t_{s.tensor}_{k}"
                    if (tex, s.tensor, k) not in samplers:
                        samplers.append((tex, s.tensor, k))
                        decl.append(f"uniform sampler2D {tex};")
                    if s.kind == "up_pool":
                        src_u = _size_uniform(s.level + 1)
                        levels[src_u] = s.level + 1
                        body_f = f"return fetch_up_pool({tex}, q, {size_u}, {src_u});"
                        up_pool[gi] = (tex, size_u, src_u)
                    else:
                        fn = "fetch_direct" if s.kind == "direct" else "fetch_filtered"
                        body_f = f"return {fn}({tex}, q, {size_u});"
                decl.append(f"vec4 {fname}(ivec2 q) {{ {body_f} }}")
                fetchers.append((gi, fname))
            gi += 1
    # the head's extra sources (the prior) are read at the pixel itself
    head_fetch = []
    for k, s in enumerate(extra):
        if s.kind != "prior":
            raise ValueError(f"pass {p.name}: a fused head reads only a prior besides its pass")
        size_u = _size_uniform(s.level)
        levels[size_u] = s.level
        head_fetch.append(f"fetch_prior(p, {size_u})")
    if has_input:
        samplers = [("u_depth", "", "depth"), ("u_normal", "", "normal")] + samplers
    if has_prior:
        samplers.append(("u_prior", "", "prior"))
    for u in sorted(levels):
        decl.insert(0, f"uniform ivec2 {u};")
    outs = p.out_groups
    taps = [(0, 0)] if p.conv is None or p.conv.kind == "conv1x1" else \
        [(t % 3 - 1, t // 3 - 1) for t in range(9)]
    halo = -min(dy for _, dy in taps)     # patch cells left of / above a block's first pixel
    partial_tex = {}
    if p.partial_in:
        for o in outs:
            tex = f"t_{p.partial_in}_{o}"
            samplers.append((tex, p.partial_in, o))
            decl.append(f"uniform sampler2D {tex};")
            partial_tex[o] = tex

    # ---- prologue: the block's input patch (block > 1), read once for its pixels
    if target == "compute":
        if block == 1:
            body.append("    if (outside(p, u_out_size)) return;")
        else:
            body.append(f"    ivec2 p0 = p * {block};")
            body.append("    if (outside(p0, u_out_size)) return;")
            side = block + 2 * halo
            for gi, fname in fetchers:
                for r in range(side):
                    for c in range(side):
                        body.append(f"    vec4 x{gi}_{r}_{c} = "
                                    f"{fname}(p0 + ivec2({c - halo}, {r - halo}));")

    # Upsampled pooled groups in unblocked literal passes: the 3×3 taps of pixel p read only
    # the 3×3 pooled cells (p >> 1) − 1 … + 1, so those are sampled once (9 filtered reads
    # instead of 36) and each tap picks its 2×2 of them by p's parity; the interpolation is
    # fetch_up_pool's, so the result has the same bits.
    shared_cells, shared_prologue = {}, []
    if block == 1 and weights == "literal" and len(taps) == 9 and up_pool:
        shared_prologue.append("    ivec2 pm = p >> 1;")
        shared_prologue.append("    bvec2 podd = equal(p & ivec2(1), ivec2(1));")
        for gi, (tex, size_u, src_u) in up_pool.items():
            for j in range(3):
                for i in range(3):
                    shared_prologue.append(
                        f"    vec4 c{gi}_{j}_{i} = sample_at({tex}, clamp(pm + ivec2({i - 1}, "
                        f"{j - 1}), ivec2(0), {src_u} - ivec2(1)), {src_u});")

            def tap_expr(dx, dy, gi=gi, size_u=size_u, src_u=src_u):
                corners = ", ".join(_up_pool_corner(gi, dx, dy, ox, oy)
                                    for ox, oy in ((0, 0), (1, 0), (0, 1), (1, 1)))
                return f"up_pool_tap(p + ivec2({dx}, {dy}), {size_u}, {src_u}, {corners})"
            shared_cells[gi] = tap_expr

    def pixel(bx, by, ind):
        """The body for output pixel ``p`` (= p0 + (bx, by) in a block)."""
        b = []
        if p.conv is not None:
            for o in outs:
                init = bias((p.conv.output, o)) if p.bias else "vec4(0.0)"
                b.append(f"{ind}vec4 acc{o} = {init};")
                if p.partial_in:
                    b.append(f"{ind}acc{o} += texelFetch({partial_tex[o]}, p, 0);")
            if weights == "ubo" and len(taps) == 9:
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
                for t in range(9):
                    for gi, fname in fetchers:
                        for o in outs:
                            mat4s.append((p.conv.output, t, o, gi))
            else:
                for t, (dx, dy) in enumerate(taps):
                    for gi, fname in fetchers:
                        if block == 1 and gi in shared_cells:
                            b.append(f"{ind}x = {shared_cells[gi](dx, dy)};")
                            x = "x"
                        elif block == 1:
                            b.append(f"{ind}x = {fname}(p + ivec2({dx}, {dy}));")
                            x = "x"
                        else:
                            x = f"x{gi}_{by + dy + halo}_{bx + dx + halo}"
                        for o in outs:
                            b.extend(mac(f"acc{o}", x, (p.conv.output, t, o, gi), ind))
        else:
            if len(fetchers) != len(outs):
                raise ValueError(f"pass {p.name}: copy pass with {len(fetchers)} inputs, "
                                 f"{len(outs)} outputs")
            for (gi, fname), o in zip(fetchers, outs):
                b.append(f"{ind}vec4 acc{o} = {fname}(p);")
        if p.act is not None:
            for o in outs:
                b.append(f"{ind}acc{o} = mix({float(p.act)!r} * acc{o}, acc{o}, "
                         f"vec4(greaterThanEqual(acc{o}, vec4(0.0))));")
        result = None
        if p.head is not None:
            b.append(f"{ind}vec4 h = {bias((p.head.output, 0))};")
            for o in outs:
                b.extend(mac("h", f"acc{o}", (p.head.output, 0, 0, o), ind))
            for k, expr in enumerate(head_fetch):
                b.append(f"{ind}vec4 xh{k} = {expr};")
                b.extend(mac("h", f"xh{k}", (p.head.output, 0, 0, len(outs) + k), ind))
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
        # ---- stores
        if p.output == "ao":
            if target == "fragment":
                b.append(f"{ind}o_0 = vec4({result}, 0.0, 0.0, 1.0);")
            elif store == "buffer":
                # the result goes to the host's layout (u_flip_y), like the inputs came from it
                b.append(f"{ind}{{ ivec2 hq = host_texel(p); "
                         f"o_0[hq.y * u_out_size.x + hq.x] = {result}; }}")
            else:
                b.append(f"{ind}imageStore(o_0, host_texel(p), vec4({result}, 0.0, 0.0, 1.0));")
        else:
            for k, o in enumerate(outs):
                v = f"fp16_saturate(acc{o})" if fp16 else f"acc{o}"
                if target == "fragment":
                    b.append(f"{ind}o_{k} = {v};")
                elif store == "buffer":
                    if fp16:
                        b.append(f"{ind}{{ vec4 v = {v}; o_{k}[p.y * u_out_size.x + p.x] = "
                                 "uvec2(packHalf2x16(v.xy), packHalf2x16(v.zw)); }")
                    else:
                        b.append(f"{ind}o_{k}[p.y * u_out_size.x + p.x] = {v};")
                else:
                    b.append(f"{ind}imageStore(o_{k}, p, {v});")
        return b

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
    # ---- weights block
    if mat4s or biases:
        decl.append("layout(std140) uniform Weights {")
        if mat4s:
            decl.append(f"    mat4 W[{len(mat4s)}];")
        if biases:
            decl.append(f"    vec4 B[{len(biases)}];")
        decl.append("};")
    # ---- outputs
    fmt = "rgba16f" if fp16 else "rgba32f"

    def out_decl(k, image_fmt, elem):
        if target == "fragment":
            return f"out vec4 o_{k};"
        if store == "buffer":
            return f"layout(std430, binding = {k}) writeonly buffer Out{k} {{ {elem} o_{k}[]; }};"
        return f"layout({image_fmt}, binding = {k}) writeonly uniform image2D o_{k};"

    if p.output == "ao":
        outputs.append(("ao", 0))
        decl.append(out_decl(0, "r32f", "float"))
    else:
        for k, o in enumerate(outs):
            outputs.append((p.output, o))
            decl.append(out_decl(k, fmt, "uvec2" if fp16 else "vec4"))
    defines = {}
    if has_input:
        norm = model.graph.norm
        defines.update(HAS_INPUT=True, DEPTH_CLAMP=float(norm["depth_clamp"]),
                       DEPTH_SCALE=float(norm["depth_scale"]))
    if has_prior:
        defines["HAS_PRIOR"] = True
    template = "nn_compute.glsl" if target == "compute" else "nn_fragment.glsl"
    text = shader_source.glsl_dir().joinpath(template).read_text()
    text = text.replace("//@generated declarations", "\n".join(decl))
    text = text.replace("//@generated body", "\n".join(body))
    name = f"{template[:-5]}:{p.name}"
    if target == "compute":
        src = shader_source.load_source(template, "COMPUTE_SHADER", defines, text=text)
    else:
        src = (shader_source.load_source(template, "VERTEX_SHADER", defines, text=text),
               shader_source.load_source(template, "FRAGMENT_SHADER", defines, text=text))
    return PassProgram(name, target, src, samplers, outputs, mat4s, biases, levels, p.level,
                       p.crop, has_input, block, defines)

